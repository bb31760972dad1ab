"""Train a flat PPO/A2C baseline (jaxhrl-flat). The code is in jaxhrl/programs/flat.py."""

from jaxhrl.programs.flat import main

if __name__ == "__main__":
    main()
