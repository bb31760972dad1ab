"""The run scaffold every trainer shares: config JSON round-trips and the resume rule (`config`),
orbax checkpoints (`checkpoint`), metrics.jsonl and TensorBoard (`metrics`), the run folder that
saves a log interval as one unit (`scaffold`), command-line plumbing (`cli`) and grids of runs
as subprocesses or Ray tasks (`grid`). Imports nothing else from jaxhrl, except `cli`'s level-id
check.
"""
