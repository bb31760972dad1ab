"""The results page's advice table from archived runs, and how finely its worst gap judges (jaxhrl-bench-advice-table). The code is in jaxhrl/benchmarks/advice_table.py."""

from jaxhrl.benchmarks.advice_table import main

if __name__ == "__main__":
    main()
