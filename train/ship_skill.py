"""Copy a skill run with its parameters alone, fit to ship (jaxhrl-ship-skill). The code is in
jaxhrl/programs/ship_skill.py."""

from jaxhrl.programs.ship_skill import main

if __name__ == "__main__":
    main()
