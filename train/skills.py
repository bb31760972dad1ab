"""Train a skill policy (jaxhrl-skills). The code is in jaxhrl/programs/skills.py."""

from jaxhrl.programs.skills import main

if __name__ == "__main__":
    main()
