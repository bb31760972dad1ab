"""Where a tiebreak run's teacher decides, by the states' best Q-value (jaxhrl-bench-near-ties). The code is in jaxhrl/benchmarks/near_ties.py."""

from jaxhrl.benchmarks.near_ties import main

if __name__ == "__main__":
    main()
