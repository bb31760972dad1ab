"""The paper's Figure 4: every method on the three test levels (jaxhrl-bench-figure4). The code is in jaxhrl/benchmarks/figure4.py."""

from jaxhrl.benchmarks.figure4 import main

if __name__ == "__main__":
    main()
