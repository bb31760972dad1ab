"""The paper's Figure 4: every method on the three test levels, several seeds, one frame budget.

Methods: flat PPO and flat A2C (train/flat.py, full observation); the DQN planner (train/planner.py)
taught by nobody (dqn), by the LLM (llm-dqn), by the mission's own goal in every state
(mission-dqn, --teacher mission: the embedded LLM's error at no LLM cost), by the BabyAI-bot
oracle (bot-dqn, --teacher bot) and by the teacher dial (dial-dqn, --teacher bot --bot-accuracy
0.6: the oracle's label with probability 0.6, otherwise a random legal choice), each taught the
planner's default way (--advice tiebreak-select; the paper's bonus and margin loss with
--planner-args="--advice direct"); and two planners that need no training and are
only evaluated: the pure LLM planner (--planner llm) and the bot oracle (--planner bot). Every
method runs on every level through the same command line; nothing is specific to a level.

Examples:
  python benchmarks/figure4.py                        # the full grid: 9 methods x 3 levels x 3 seeds, 1e6 frames
  python benchmarks/figure4.py --quick                # CI smoke test: 1 seed, 256 frames, tiny networks
  python benchmarks/figure4.py --ray 10.0.0.5:6379    # each (method, level, seed) as a task on a Ray cluster
  python benchmarks/figure4.py --summary-only         # run nothing: summarise what is finished so far

Evaluation: greedy policies on held-out episode seeds (the planners' eval/* metrics; the flat
runs evaluate with --eval-greedy), every --log-interval frames. The evaluation-only planners are
deterministic given those episodes (the skills' actions are sampled from a fixed key), so they
run once per level, not once per seed.

Runs and the archive: each run is a folder <run-root>/<level>/<method>-s<seed>; a finished run is
never run again and a killed one resumes, so the command can be repeated. As each run finishes
its small outputs (metrics.jsonl, config.json, cpu.json with its CPU seconds, provenance.jsonl
with each invocation's commit, XLA flags, library versions and CPU, and an evaluation-only run's
result.json; never checkpoints, replay, tensorboard or label caches) are
copied, file by file through a temporary name, to <archive>/<level>/<method>-s<seed>/:
--archive, default docs/figure4 (none with --quick unless given; --archive "" for none). A run
finished in the archive counts as finished even when its run folder is gone, so the grid can be
spread over days on a machine that does not keep runs/: repeat the command each day and commit
the archive (a run killed with its run folder lost starts again).

Statistics, per level and method: the mean over seeds of the final held-out success rate and
return with a 95% percentile-bootstrap interval of the mean (10,000 resamples from a fixed
generator seed, so the intervals repeat; none with one seed); the same at every curve point (the
plots' bands); the frames at which the seed-mean success curve first reaches 0.5, also per seed
and with a bootstrap interval of the seeds' mean; and the runs' CPU time, in all. A partly done
grid is summarised from what is finished (run folder, else archive); the runs not finished yet
are left out and listed under the table. The summary always covers the whole grid (every
--summary-methods method, by default all, every --summary-levels level, by default the three test
levels, and seeds 1 2 3, plus what --methods, --levels and --seeds add), so a command that runs a
part of it (--methods bot) never writes the record of that part over the record of the rest;
--quick summarises its own grid only.

Denser evaluations of the first frames, where frames to 0.5 success is decided, are a grid of
their own: e.g. --methods bot-dqn dqn --summary-methods bot-dqn dqn --frames 100000
--log-interval 5000 --planner-args="--dqn.eps-fraction 2.5" --run-root runs/figure4-early
--archive docs/figure4-early (epsilon then decays as in the first 100k frames of a 1e6-frame run).

Writes <run-root>/results.json (one row per level and method, curves included),
<run-root>/<level>.png and <run-root>/figure4.md, and copies them to the archive; the last line
on stdout is one JSON object of all figures (no curves).
"""


from __future__ import annotations

import json
import os
import sys

from jaxhrl.benchmarks.figure4.methods import Figure4Config, jobs, validate, whole_grid
from jaxhrl.benchmarks.figure4.report import table, write_outputs
from jaxhrl.benchmarks.figure4.runs import archive_finished, run_grid, unfinished
from jaxhrl.benchmarks.figure4.summary import figures, summarise
from jaxhrl.runs import cli
from jaxhrl.runs import cluster


def main(args=None) -> dict:
    cfg = cli.parse(Figure4Config, args, description=__doc__).resolved()
    try:
        validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    if cfg.ray and not cfg.summary_only:  # before anything is written: an unusable cluster leaves no run root
        try:
            cluster.connect_ray(cfg.ray, cfg.ray_ship_code, cfg.ray_timeout)
        except cluster.ClusterError as err:
            print(f"error: {err}", file=sys.stderr, flush=True)
            # not SystemExit: a ray.init given up on may hold threads that would keep the
            # interpreter from exiting
            os._exit(2)
    try:
        for folder in filter(None, (cfg.run_root, cfg.archive_root)):
            cli.ensure_writable_dir(folder)
    except cli.UsageError as err:
        cli.fail(str(err))
    if not cfg.summary_only:
        run_grid(cfg, jobs(cfg))
    whole = whole_grid(cfg)
    archive_finished(whole, jobs(whole))  # so that the archived summary rests on archived runs
    rows, missing = summarise(whole), unfinished(whole)
    write_outputs(whole, rows, missing)
    print(table(rows, missing))
    out = figures(whole, rows)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
