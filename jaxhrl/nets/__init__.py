"""The Flax networks, pure functions of parameters: the skill / flat-baseline actor-critic (the
BabyAI "basic" model, `actor_critic`) and the planner's Q-network (`planner`). May import
`jaxhrl.env` (vocabulary and grid sizes) only.
"""
