"""The Figure 4 report: one PNG of curves per level, the markdown table (figure4.md) and the
files written beside the runs and in the archive."""

from __future__ import annotations

import json
import pathlib

from jaxhrl.benchmarks.figure4.methods import METHODS, Figure4Config
from jaxhrl.benchmarks.statistics import BOOTSTRAP_RESAMPLES, SUCCESS_THRESHOLD
from jaxhrl.runs import archive as archiving


def plot(rows: list[dict], path: pathlib.Path, level: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for row in rows:
        colour = f"C{list(METHODS).index(row['method'])}"  # a method keeps its colour on every level
        for ax, key in zip(axes, ("success", "return")):
            if row["curves"] is None:  # evaluation-only planner: a constant, as in the paper
                ax.axhline(row[key]["mean"], color=colour, linestyle="--",
                           label=f"{row['method']} (no training)")
                continue
            frames, curve = row["curves"]["frames"], row["curves"][key]
            seeds = len(row["seeds"])
            ax.plot(frames, curve["mean"], color=colour, marker="o", markersize=3,
                    label=f"{row['method']} ({seeds} seed{'s' * (seeds > 1)})")
            if curve["ci95"] is not None:
                ax.fill_between(frames, *curve["ci95"], color=colour, alpha=0.2)
    for ax, title in zip(axes, ("held-out success rate (greedy)", "held-out return (greedy)")):
        ax.set_xlabel("frames")
        ax.set_ylim(-0.02, 1.02)  # success rates and BabyAI returns both lie in [0, 1]
        ax.set_title(f"{level}: {title}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.text(0.01, 0.01, "bands: 95% bootstrap interval of the mean over seeds", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _interval(stats: dict) -> str:
    ci = stats["ci95"]
    return f"{stats['mean']:.3f}" + ("" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]")


def _frames(frames: int | None) -> str:
    return "never" if frames is None else f"{frames:,}"


def _frames_to_half(row: dict) -> str:
    if not row["trained"]:
        return "-"
    per_seed, ci = row["frames_to_0.5_per_seed"], row.get("frames_to_0.5_ci95")
    seeds = f" ({' / '.join(map(_frames, per_seed))})" if len(per_seed) > 1 else ""
    interval = "" if ci is None else f" [{ci[0]:,.0f}, {ci[1]:,.0f}]"
    return _frames(row["frames_to_0.5"]) + seeds + interval


TABLE_HEADER = ("| level | method | seeds | frames | episodes | success: mean [95% CI] "
                "| return: mean [95% CI] | frames to 0.5 success | paper return (read off its plot) | fps |")
TABLE_NOTE = (f"95% CI: percentile bootstrap of the mean over seeds ({BOOTSTRAP_RESAMPLES:,} "
              f"resamples; none with one seed). Frames to {SUCCESS_THRESHOLD} success: the first evaluation "
              "at which the seed-mean success rate reaches it (per seed in parentheses; in brackets the 95% "
              "bootstrap interval of the seeds' mean, when every seed reached it). Paper return: read "
              "by eye from the plot of the paper's Fig. 4 (training-time return, one seed), not a number "
              "the paper states.")


def cpu_note(rows: list[dict]) -> str:
    """The grid's total CPU time so far, as its runs recorded it (user + system, all threads)."""
    runs = sum(len(row["seeds"]) for row in rows)
    unrecorded = sum(row["cpu_unrecorded_runs"] for row in rows)
    hours = sum(row["cpu_hours"] for row in rows)
    note = f"CPU time of the finished runs: {hours:.1f} h over {runs - unrecorded} of them"
    return note + (f" ({unrecorded} finished before runs recorded it)." if unrecorded else ".")


def table(rows: list[dict], missing: list[str] = ()) -> str:
    lines = [TABLE_HEADER, "|---" * (TABLE_HEADER.count("|") - 1) + "|"]
    for row in rows:
        frames = f"{row['frames']:,}" if row["trained"] else "eval only"
        fps = "-" if row["fps_mean"] is None else f"{row['fps_mean']:.0f}"
        episodes = " / ".join(map(str, row["episodes"])) if isinstance(row["episodes"], list) else row["episodes"]
        lines.append(f"| {row['level']} | {row['method']} | {len(row['seeds'])} | {frames} "
                     f"| {episodes} | {_interval(row['success'])} | {_interval(row['return'])} "
                     f"| {_frames_to_half(row)} | {row['paper_return'] or '-'} | {fps} |")
    lines += ["", TABLE_NOTE, "", cpu_note(rows)]
    if missing:
        lines += ["", f"Not finished yet ({len(missing)}): {', '.join(missing)}."]
    return "\n".join(lines) + "\n"


def write_outputs(cfg: Figure4Config, rows: list[dict], missing: list[str]) -> None:
    """results.json, figure4.md and one PNG per level with results, in run_root and the archive."""
    names = ["results.json", "figure4.md"]
    (cfg.run_root / "results.json").write_text(json.dumps(rows, indent=1) + "\n")
    (cfg.run_root / "figure4.md").write_text(table(rows, missing))
    for level in cfg.levels:
        level_rows = [row for row in rows if row["level"] == level]
        if level_rows:
            plot(level_rows, cfg.run_root / f"{level}.png", level)
            names.append(f"{level}.png")
    if cfg.archive_root:
        for name in names:
            archiving.copy_atomic(cfg.run_root / name, cfg.archive_root / name)
