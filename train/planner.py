"""Train the planner, or evaluate a fixed one (jaxhrl-planner). The code is in jaxhrl/programs/planner.py."""

from jaxhrl.programs.planner import main

if __name__ == "__main__":
    main()
