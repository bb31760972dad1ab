"""Teacher ablation of the planner (jaxhrl-bench-ablation). The code is in jaxhrl/benchmarks/ablation.py."""

from jaxhrl.benchmarks.ablation import main

if __name__ == "__main__":
    main()
