"""Environment and training throughput of the skill trainer (jaxhrl-bench-throughput). The code is in jaxhrl/benchmarks/throughput.py."""

from jaxhrl.benchmarks.throughput import main

if __name__ == "__main__":
    main()
