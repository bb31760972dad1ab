"""Evaluate a planner run on held-out episodes (jaxhrl-eval-planner). The code is in jaxhrl/programs/eval_planner.py."""

from jaxhrl.programs.eval_planner import main

if __name__ == "__main__":
    main()
