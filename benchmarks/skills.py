"""Every shipped skill on its hardest level and commanded inside the test levels (jaxhrl-bench-skills). The code is in jaxhrl/benchmarks/skills.py."""

from jaxhrl.benchmarks.skills import main

if __name__ == "__main__":
    main()
