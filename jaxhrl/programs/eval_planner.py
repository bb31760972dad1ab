"""Evaluate a trained planner run (with the skills it was trained with) on held-out episodes;
the last line is one JSON object. ``--gif PATH`` also renders one episode as an animated GIF with
the current (skill, goal) written on each frame.

Example: python train/eval_planner.py --run-dir runs/planner --episodes 200 --gif runs/planner/episode.gif
"""

from __future__ import annotations

import dataclasses
import pathlib

from jaxhrl.runs import cli  # noqa: E402


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    run_dir: pathlib.Path
    """A run folder written by train/planner.py."""
    episodes: int = 200
    """Held-out episodes (seeds never used in training)."""
    env: str | None = None
    """Level to evaluate on; default: the level the run trained on (grid size may differ)."""
    gif: pathlib.Path | None = None
    """Also write one episode (held-out seed 0) as an animated GIF here."""
    skills_dir: pathlib.Path | None = None
    """Skills to run the planner with; default: the run's own."""
    skill_temperature: float | None = None
    """Temperature of the skills' sampled actions; default: the run's own (or, if it took the
    skill set's, that set's)."""
    oracle_agreement: bool = False
    """Also report how often the planner's choice is the BabyAI-bot oracle's (exact and same
    skill), over the decisions the oracle answers: where a planner's plan differs from the
    oracle's, beyond what success shows."""


def main(args=None) -> dict:
    cfg = cli.parse(EvalConfig, args, description=__doc__)
    cli.check_eval_args(cfg.run_dir, cfg.episodes, cfg.env, "planner")
    if cfg.gif is not None:
        cli.check_output(cfg.gif, "--gif")
    from jaxhrl.planner.evaluation import evaluate_planner, greedy_dqn
    from jaxhrl.planner.gif import EpisodeRecorder
    from jaxhrl.planner.training import load_planner
    from jaxhrl.skills.frozen import load_skills

    train_cfg, params, q_values = cli.load_run(load_planner, cfg.run_dir)
    temperature = train_cfg.skill_temperature if cfg.skill_temperature is None else cfg.skill_temperature
    skills = cli.load_run(load_skills, cfg.skills_dir or train_cfg.skills_dir, temperature)
    env_id = cfg.env or train_cfg.env
    choose = greedy_dqn(q_values, params, train_cfg.mask_absent)
    result = evaluate_planner(choose, env_id, cfg.episodes, skills, train_cfg.max_option_frames, train_cfg.gamma,
                              mask_achieved=train_cfg.mask_achieved, oracle_agreement=cfg.oracle_agreement)
    if cfg.gif is not None:
        recorder = EpisodeRecorder()
        evaluate_planner(choose, env_id, 1, skills, train_cfg.max_option_frames, train_cfg.gamma,
                         max_parallel=1, on_step=recorder, mask_achieved=train_cfg.mask_achieved)
        recorder.save(cfg.gif)
    line = {"env": env_id, "episodes": cfg.episodes, **result}
    return cli.print_line(line)


if __name__ == "__main__":
    main()
