"""The results page's advice table, made from archived runs, and how finely its worst gap can judge.

Example: python benchmarks/advice_table.py
--rows names a JSON file {"columns": [frames, ...], "rows": [{"advice": ..., "teacher": ...,
"runs": [run folders, relative to the file]}, ...]} whose first row is the baseline (pure DQN).
Each run folder's metrics.jsonl gives its held-out success at every evaluation. Printed, one
markdown row per entry: the seeds, the seeds' mean success at each column's frames, the final
evaluation's mean with the 95 % percentile-bootstrap interval of the seeds' mean (`statistics`),
and the worst gap: the lowest difference of the seeds' mean to the baseline's over the
evaluations from --from-frames on (up to where the row's runs stopped), and "repeat as low"
(below).

How finely a worst gap judges: a method that is the baseline itself, run again with as many
seeds, would still show a gap below 0 at some evaluation. The chance of that is estimated by
drawing two sets of seeds, with replacement, from the baseline's own curves (each seed's whole
curve minus the seeds' mean, scaled by sqrt(n / (n - 1)) so that its spread is unbiased; a
whole curve per seed, so a seed that is slow at one evaluation stays slow at the next) and
taking the worst gap of one set's mean to the other's: its median, and the share of draws that
stay within --tolerance; and for each row, the share of draws (the first set as many seeds as
the row, over the row's evaluations) whose worst gap is at or below the row's ("repeat_share":
how often the baseline itself would look as bad). The last line is one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np

from jaxhrl.benchmarks.statistics import BOOTSTRAP_SEED, bootstrap_ci95
from jaxhrl.runs import cli
from jaxhrl.runs import grid as experiments


@dataclasses.dataclass(frozen=True)
class Args:
    rows: pathlib.Path = pathlib.Path("docs/advice/table.json")
    """The table's rows and columns (see above); the first row is the baseline."""
    from_frames: int = 100_000
    """The worst gap reads the evaluations from these frames on."""
    tolerance: float = 0.03
    """A worst gap no lower than minus this counts as within it (the resolution figure)."""
    draws: int = 100_000
    """Draws of the resolution estimate."""


def success_curve(run_dir: pathlib.Path) -> dict[int, float]:
    """{frames: held-out success} of a run folder's evaluations; ValueError if it has none."""
    curve = {ln["frames"]: ln["eval/success_rate"] for ln in experiments.metrics(run_dir) if "eval/success_rate" in ln}
    if not curve:
        raise ValueError(f"{str(run_dir)!r} holds no evaluation")
    return curve


def seeds_curve(curves: list[dict]) -> tuple[list[int], np.ndarray]:
    """(the frames every curve has, [seeds, frames] successes there)."""
    frames = sorted(set.intersection(*(set(c) for c in curves)))
    return frames, np.array([[c[f] for f in frames] for c in curves], float)


def worst_gap(frames, mean, base: dict[int, float], from_frames: int) -> float | None:
    gaps = [m - base[f] for f, m in zip(frames, mean) if f >= from_frames and f in base]
    return min(gaps) if gaps else None


def repeat_worst_gaps(values: np.ndarray, draws: int, seeds: int | None = None,
                      seed: int = BOOTSTRAP_SEED) -> np.ndarray:
    """[draws] worst gaps (over the columns of ``values``, [seeds, points]) of the mean of
    ``seeds`` curves (default: as many as ``values`` has) to the mean of as many as ``values``
    has, both drawn with replacement from its seeds' centred, rescaled curves."""
    n = len(values)
    centred = (values - values.mean(0)) * np.sqrt(n / (n - 1))
    rng = np.random.default_rng(seed)
    one = centred[rng.integers(0, n, (draws, seeds or n))].mean(1)
    other = centred[rng.integers(0, n, (draws, n))].mean(1)
    return (one - other).min(1)


def table(spec: dict, root: pathlib.Path, from_frames: int, draws: int):
    """(the markdown lines, one dict of figures per row, the baseline's (frames, [seeds, frames]
    successes)); each row's ``repeat_share``: how often
    the baseline run again with the row's seed count, over the row's evaluations, shows a worst
    gap at or below the row's (`repeat_worst_gaps`; None for the baseline or a one-seed baseline)."""
    columns, rows = spec["columns"], spec["rows"]
    lines = ["| advice | teacher | seeds | " + " | ".join(_frames_name(c) for c in columns) + " | final | worst gap | repeat as low |",
             "|---" * (len(columns) + 6) + "|"]
    figures, base = [], None
    for i, row in enumerate(rows):
        folders = [root / r for r in row["runs"]]
        frames, values = seeds_curve([success_curve(d) for d in folders])
        mean = values.mean(0)
        if base is None:
            base, base_frames, base_values = dict(zip(frames, mean)), frames, values
        final = values[:, -1]
        ci = bootstrap_ci95(final)
        gap = None if i == 0 else worst_gap(frames, mean, base, from_frames)
        share = None
        if gap is not None and len(base_values) > 1:
            points = [k for k, f in enumerate(base_frames) if from_frames <= f <= frames[-1]]
            share = float((repeat_worst_gaps(base_values[:, points], draws, len(values)) <= gap + 1e-9).mean())
        seeds = [d.name.rsplit("-s", 1)[-1] for d in folders]
        at = dict(zip(frames, mean))
        cells = [f"{at[c]:.2f}" if c in at else "-" for c in columns]
        final_cell = f"{final.mean():.3f}" + ("" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]")
        if frames[-1] != columns[-1]:
            final_cell += f" (at {_frames_name(frames[-1])})"
        lines.append(f"| {row['advice']} | {row['teacher']} | {', '.join(seeds)} | " + " | ".join(cells)
                     + f" | {final_cell} | {'-' if gap is None else f'{gap:+.2f}'} | {'-' if share is None else f'{share:.0%}'} |")
        figures.append({"advice": row["advice"], "teacher": row["teacher"], "seeds": seeds,
                        "last_frames": frames[-1], "final": float(final.mean()),
                        "final_ci95": None if ci is None else [float(ci[0]), float(ci[1])],
                        "worst_gap": gap, "repeat_share": share, "at": {str(c): float(at[c]) for c in columns if c in at}})
    return lines, figures, (base_frames, base_values)


def _frames_name(frames: int) -> str:
    return f"{frames // 1_000_000}M" if frames % 1_000_000 == 0 else f"{frames // 1000}k"


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    if args.draws <= 0 or args.tolerance < 0:
        cli.fail("--draws must be positive and --tolerance not negative")
    try:
        spec = json.loads(pathlib.Path(args.rows).read_text())
        root = pathlib.Path(args.rows).parent
        lines, figures, (frames, values) = table(spec, root, args.from_frames, args.draws)
    except (OSError, ValueError, KeyError, TypeError, IndexError) as err:
        cli.fail(f"cannot make the table from {str(args.rows)!r}: {type(err).__name__}: {err}")
    print("\n".join(lines))
    points = [i for i, f in enumerate(frames) if f >= args.from_frames]
    resolution = None
    if len(values) > 1 and points:
        gaps = repeat_worst_gaps(values[:, points], args.draws)
        resolution = {"seeds": len(values), "median_worst_gap": float(np.median(gaps)),
                      "within_tolerance": float((gaps >= -args.tolerance).mean())}
        print(f"\nThe baseline run again with {len(values)} seeds: median worst gap {resolution['median_worst_gap']:+.3f}, "
              f"within -{args.tolerance} in {resolution['within_tolerance']:.1%} of {args.draws} draws")
    return cli.print_line({"rows": figures, "baseline_repeat": resolution, "from_frames": args.from_frames,
                           "tolerance": args.tolerance})
