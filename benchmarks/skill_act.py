"""The frozen skills' act step grouped by skill against all four skills on the whole batch. The code is in jaxhrl/benchmarks/skill_act.py."""

from jaxhrl.benchmarks.skill_act import main

if __name__ == "__main__":
    main()
