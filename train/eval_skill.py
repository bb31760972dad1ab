"""Evaluate a skill run on held-out episodes (jaxhrl-eval-skill). The code is in jaxhrl/programs/eval_skill.py."""

from jaxhrl.programs.eval_skill import main

if __name__ == "__main__":
    main()
