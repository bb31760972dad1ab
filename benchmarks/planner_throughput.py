"""Planner training and evaluation frames/s against the env-only bound, per level (jaxhrl-bench-planner-throughput). The code is in jaxhrl/benchmarks/planner_throughput.py."""

from jaxhrl.benchmarks.planner_throughput import main

if __name__ == "__main__":
    main()
