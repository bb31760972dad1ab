"""jaxhrl: LLM-augmented hierarchical reinforcement learning on BabyAI, in JAX.

Subpackages, with imports pointing one way: `env` -> `nets` -> `rl` -> `skills` -> `teachers`
-> `planner`; `runs` is the run scaffold the trainers share; `programs` and `benchmarks` are the
command-line layer on top.
"""
