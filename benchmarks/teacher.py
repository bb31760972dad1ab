"""Agreement and latency of a planner teacher against the bot oracle (jaxhrl-bench-teacher). The code is in jaxhrl/benchmarks/teacher.py."""

from jaxhrl.benchmarks.teacher import main

if __name__ == "__main__":
    main()
