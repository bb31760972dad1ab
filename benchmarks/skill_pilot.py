"""Skill network pilot with equal compute per candidate (jaxhrl-bench-skill-pilot). The code is in jaxhrl/benchmarks/skill_pilot.py."""

from jaxhrl.benchmarks.skill_pilot import main

if __name__ == "__main__":
    main()
