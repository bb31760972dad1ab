"""Where a tiebreak run's teacher decides: its latest checkpoint read on the states of its replay.

Example: python benchmarks/near_ties.py --run-dir runs/planner
Under --advice tiebreak the planner takes the prior's choice (the teacher as the prior has learnt
it) wherever its Q-value is within delta of the best. This reads the run's newest checkpoint and
replay file, samples states among the latest options there, and splits them by their best
Q-value: for each band, its share of the states, how often the prior's choice is a near tie by
delta as an amount of Q-value and as a share of the best (`--tiebreak-relative`), and how many
choices are within delta of the best. Where the best is near 0 (a state the DQN has not learnt to
get out of), nearly every choice ties, and the absolute rule lets the teacher decide all of them.
The last line is one JSON object.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from jaxhrl.runs import cli
from jaxhrl.runs import config as run_config

BANDS = ((-np.inf, 0.1), (0.1, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, np.inf))  # of the best Q-value
CHUNK = 512  # states per forward pass


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: pathlib.Path
    """A train/planner.py run folder trained with --advice tiebreak or tiebreak-select."""
    states: int = 4096
    """States sampled (without replacement) among the latest options of the replay."""
    recent: int = 20_000
    """How many of the replay's latest options the states are sampled from."""
    delta: float | None = None
    """The tie threshold; default: the run's --filter-delta."""
    seed: int = 0


def near_ties(best: np.ndarray, gap: np.ndarray, ties: np.ndarray, delta: float) -> dict:
    """The figures of states with best Q-values ``best``, the prior's choice ``gap`` below it and
    ``ties`` choices within ``delta`` of it: overall and per band of `BANDS`."""
    absolute, relative = gap <= delta, gap <= delta * np.maximum(best, 0.0)
    out = {"near_absolute": float(absolute.mean()), "near_relative": float(relative.mean()), "bands": []}
    for lo, hi in BANDS:
        rows = (best >= lo) & (best < hi)
        band = {"best_q_from": None if np.isinf(lo) else lo, "best_q_to": None if np.isinf(hi) else hi,
                "share": float(rows.mean())}
        if rows.any():
            band.update(near_absolute=float(absolute[rows].mean()), near_relative=float(relative[rows].mean()),
                        choices_within_delta=float(ties[rows].mean()))
        out["bands"].append(band)
    return out


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    if args.states <= 0 or args.recent < args.states:
        cli.fail(f"--states must be positive and at most --recent ({args.recent}), got {args.states}")
    cli.check_eval_args(args.run_dir, 1, None, "planner")
    import jax

    from jaxhrl.planner.config import TIEBREAK_ADVICE, PlannerTrainConfig
    from jaxhrl.planner.dqn import masked
    from jaxhrl.planner.learner import grid_shape, planner_net
    from jaxhrl.planner.prior import PriorQNet
    from jaxhrl.planner.replay import ReplayBuffer
    from jaxhrl.planner.training import load_planner

    cfg = cli.load_run(run_config.load, PlannerTrainConfig, args.run_dir)
    if cfg.advice not in TIEBREAK_ADVICE:
        cli.fail(f"the run's --advice is {cfg.advice!r}: this benchmark reads {' or '.join(TIEBREAK_ADVICE)} runs")
    _, params, _ = cli.load_run(load_planner, args.run_dir)
    files = sorted((pathlib.Path(args.run_dir) / "replay").glob("*.npz"), key=lambda p: int(p.stem))
    replay = ReplayBuffer(cfg.dqn.buffer_size, grid_shape(cfg.env))
    if not files:
        cli.fail(f"{str(args.run_dir)!r} holds no replay file")
    try:
        replay.load(files[-1])
    except ValueError as err:
        cli.fail(str(err))
    if replay.size < args.states:
        cli.fail(f"the replay holds {replay.size} options, fewer than --states {args.states}")
    delta = cfg.filter_delta if args.delta is None else args.delta
    net = planner_net(cfg)
    forward = jax.jit(lambda p, g, t, m: net.apply(p, g, t, m, method=PriorQNet.q_and_prior_logits))
    latest = (replay.cursor - 1 - np.arange(min(replay.size, args.recent))) % replay.size
    idx = np.random.default_rng(args.seed).choice(latest, args.states, replace=False)
    d, parts = replay.data, []
    for start in range(0, args.states, CHUNK):
        rows = idx[start:start + CHUNK]
        length = int(d["mask"][rows].sum(-1).max(initial=1))
        q, logits = forward(params, d["grid"][rows], d["tokens"][rows, :length], d["mask"][rows, :length])
        q, logits = (np.asarray(masked(x, d["valid"][rows])) for x in (q, logits))
        best = q.max(-1)
        gap = best - q[np.arange(len(rows)), logits.argmax(-1)]
        parts.append((best, gap, (q >= best[:, None] - delta).sum(-1)))
    best, gap, ties = (np.concatenate(x) for x in zip(*parts))
    out = {"run_dir": str(args.run_dir), "frames": int(files[-1].stem), "states": args.states, "delta": delta,
           **near_ties(best, gap, ties, delta)}
    print(f"{args.run_dir} at {out['frames']} frames: the prior's choice within {delta} of the best in "
          f"{out['near_absolute']:.2f} of {args.states} states, within {delta} of the best's value in "
          f"{out['near_relative']:.2f}")
    for band in out["bands"]:
        if "near_absolute" in band:
            lo, hi = band["best_q_from"], band["best_q_to"]
            where = f"below {hi}" if lo is None else f"{lo} and above" if hi is None else f"{lo} to {hi}"
            print(f"  best Q {where}: {band['share']:.2f} of the states, "
                  f"near {band['near_absolute']:.2f} (absolute) / {band['near_relative']:.2f} (relative), "
                  f"{band['choices_within_delta']:.1f} choices within delta")
    cli.print_line(out)
    return out


if __name__ == "__main__":
    main()
