"""How goto/pickup skills fail on held-out episodes (jaxhrl-bench-skill-failures). The code is in jaxhrl/benchmarks/skill_failures.py."""

from jaxhrl.benchmarks.skill_failures import main

if __name__ == "__main__":
    main()
