"""Train the hierarchical planner (a DQN over the 48 skill/goal choices, taught by an LLM, the
BabyAI bot or nobody), or evaluate a fixed planner that needs no training (--planner bot, llm or
human; see `jaxhrl-planner --planner bot --help`).

With no flags this is the main job: the LLM-augmented DQN planner on BabyAI-GoToImpUnlock-v0 with
the default skill set (the --skills-dir default) and the embedded LLM (llama.cpp, model from PyPI).

Examples:
  jaxhrl-planner                                   # LLM+DQN, defaults (= python train/planner.py)
  jaxhrl-planner --teacher none --frames 1000000   # pure DQN planner (ablation)
  jaxhrl-planner --planner bot --eval-episodes 200 # bot-oracle planner, prints one JSON line
Writes <run-dir>/metrics.jsonl, <run-dir>/tensorboard/, orbax checkpoints in <run-dir>/checkpoints/,
the replay beside each checkpoint in <run-dir>/replay/ and (teacher llm) the label cache
<run-dir>/llm_labels.sqlite.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sqlite3
import sys

from jaxhrl.env import envs, grammar
from jaxhrl.planner.config import SELECT_ADVICE, FixedPlannerConfig, PlannerTrainConfig
from jaxhrl.runs import cli
from jaxhrl.teachers.base import BOT_LABEL_FILE
from jaxhrl.teachers.cache import DB_NAME, ForeignLabels

LABEL_FILE = DB_NAME  # the LLM teacher's label cache in the run folder
FIXED_DOC = """Evaluate a planner that needs no training on held-out episodes and print one JSON line:
the BabyAI-bot oracle (the upper bound with these skills), the LLM asked at every decision, or a
human. Example: jaxhrl-planner --planner bot --eval-episodes 200"""


@dataclasses.dataclass(frozen=True)
class FixedPlannerArgs(FixedPlannerConfig):
    progress: bool = True
    """Show a progress bar of the episodes on stderr (bot and llm; the human planner's terminal
    shows the states instead)."""


def validate(cfg):
    """Check user input before anything is written; returns the config to run (with --resume, the
    saved one, which is checked the same way)."""
    fixed = isinstance(cfg, FixedPlannerConfig)
    if not fixed:
        cfg = cli.resume_or_new(cfg)
    try:
        envs.check_env_id(cfg.env)
    except ValueError as err:
        raise cli.UsageError(str(err)) from None
    cli.check_ranges(cfg)
    if not fixed and cfg.explore_advice > 0 and cfg.teacher == "none":
        raise cli.UsageError("--explore-advice needs a teacher (--teacher llm, bot or mission): the advisor learns "
                             "its labels")
    if not fixed and cfg.advice != "direct" and cfg.teacher == "none":
        raise cli.UsageError(f"--advice {cfg.advice} needs a teacher (--teacher llm, bot or mission): it decides "
                             "where labels count")
    if not fixed and cfg.probe_envs and (cfg.advice not in SELECT_ADVICE or not 0 < cfg.probe_envs < cfg.num_envs):
        raise cli.UsageError(f"--probe-envs {cfg.probe_envs} needs --advice select, prior-select or tiebreak-select "
                             f"and must be below --num-envs ({cfg.num_envs})")
    if not fixed and cfg.dqn.warmup > cfg.dqn.buffer_size:
        raise cli.UsageError(f"--dqn.warmup {cfg.dqn.warmup} exceeds --dqn.buffer-size {cfg.dqn.buffer_size}: "
                             "no gradient step would ever run")
    check_skills(cfg.skills_dir)
    uses_llm = cfg.planner == "llm" if fixed else cfg.teacher == "llm"
    if uses_llm and cfg.llm.backend == "openai" and not (cfg.llm.base_url and cfg.llm.model):
        raise cli.UsageError("--llm.backend openai needs --llm.base-url and --llm.model")
    if uses_llm and cfg.llm.backend == "embedded":
        check_model(cfg.llm.model_path)
    if fixed:
        return cfg
    cli.ensure_writable_dir(cfg.run_dir)
    return cfg


def check_model(model_path) -> None:
    """The embedded model (``--llm.model-path``, else the wheel's) is a whole GGUF file: llama.cpp
    would find out only after the run has started, with a traceback."""
    from jaxhrl.teachers import gguf
    from jaxhrl.teachers.backends import smollm2_path

    if model_path is not None and not pathlib.Path(model_path).is_file():
        raise cli.UsageError(f"--llm.model-path {model_path}: no such file")
    try:
        path = model_path or smollm2_path()
        gguf.check(path)
    except FileNotFoundError as err:
        raise cli.UsageError(str(err)) from None
    except (OSError, gguf.NotGGUF) as err:
        option = "--llm.model-path " if model_path is not None else "the embedded model "
        raise cli.UsageError(f"{option}{path}: {err}") from None


def check_skills(skills_dir) -> None:
    """The four skill run folders exist and their config.json files load (checkpoints are read,
    newest intact first, when the skills are loaded)."""
    from jaxhrl.runs import config as run_config
    from jaxhrl.skills.config import read_config

    if not all((skills_dir / s / "config.json").exists() for s in grammar.SKILLS):
        raise cli.UsageError(f"--skills-dir {str(skills_dir)!r} lacks one of {'/'.join(grammar.SKILLS)}")
    for skill in grammar.SKILLS:
        try:
            read_config(skills_dir / skill)
        except run_config.ConfigError as err:
            raise cli.UsageError(str(err)) from None
    from jaxhrl.skills.frozen import set_temperature

    try:
        set_temperature(skills_dir)
    except ValueError as err:  # includes a skills.json that is no JSON
        raise cli.UsageError(str(err)) from None


def evaluate_fixed_planner(cfg: FixedPlannerConfig) -> dict:
    from jaxhrl.planner import evaluation
    from jaxhrl.skills.frozen import load_skills
    from jaxhrl.teachers.backends import EndOfInput
    from jaxhrl.teachers.factory import make_teacher

    skills = load_skills(cfg.skills_dir, cfg.skill_temperature)
    max_option_frames = cfg.max_option_frames
    teacher = None
    if cfg.planner == "bot":
        choose = evaluation.bot_planner()
    else:  # llm or human: asked at every decision, through the label cache in the run dir
        cli.ensure_writable_dir(cfg.run_dir)
        teacher = make_teacher(cfg.planner, cfg.llm, cfg.run_dir)
        choose = evaluation.teacher_planner(teacher)
        if cfg.planner == "llm":
            max_option_frames = cfg.query_interval
    line = {"env": cfg.env, "episodes": cfg.eval_episodes, "planner": cfg.planner}
    bar = EpisodeBar(cfg.eval_episodes, getattr(cfg, "progress", True) and cfg.planner != "human")
    try:
        result = evaluation.evaluate_planner(choose, cfg.env, cfg.eval_episodes, skills, max_option_frames,
                                             cfg.gamma, max_parallel=1 if cfg.planner == "human" else 16,
                                             on_step=bar)
        bar.finished()
        line.update(result)
    except EndOfInput:
        # The person is done: the episode under way ends here, with no figures for it or the rest.
        print(f"end of input: the human planner stopped in episode {bar.begun} of {cfg.eval_episodes}; "
              "no evaluation figures", file=sys.stderr)
        line.update(stopped="end of input", episodes_begun=bar.begun)
    finally:
        bar.close()
        if teacher is not None:
            teacher.close()
    if teacher is not None:
        line.update({k: v for k, v in teacher.stats().items() if k in TEACHER_FIGURES})
    return line


class EpisodeBar:
    """A progress bar of the episodes begun, fed by `evaluate_planner`'s ``on_step``."""

    def __init__(self, episodes: int, show: bool):
        import tqdm

        self.episodes, self.begun = episodes, 1
        self._bar = tqdm.tqdm(total=episodes, unit="episode", disable=not show, dynamic_ncols=True)

    def __call__(self, runner) -> None:
        begun = min(self.episodes, int(runner.vec.episodes.sum()))
        if begun != self.begun:
            self.begun = begun
            self._bar.n = max(0, begun - len(runner.vec.episodes))  # those certainly finished
            self._bar.refresh()

    def finished(self) -> None:
        self._bar.n = self.episodes
        self._bar.refresh()

    def close(self) -> None:
        self._bar.close()


TEACHER_FIGURES = ("teacher/labels", "teacher/invalid", "teacher/errors", "teacher/hit_rate",
                   "teacher/latency_p50", "teacher/latency_p95", "teacher/prompt_tokens")


def planner_kind(args: list[str]) -> str:
    """The value of --planner in ``args`` (dqn when absent)."""
    for i, arg in enumerate(args):
        if arg == "--planner" and i + 1 < len(args):
            return args[i + 1]
        if arg.startswith("--planner="):
            return arg.split("=", 1)[1]
    return "dqn"


def main(args=None) -> dict:
    args = list(sys.argv[1:] if args is None else args)
    kind = planner_kind(args)
    if kind == "dqn":  # the training program; --planner dqn is its default, not one of its options
        args = [a for i, a in enumerate(args) if not (a in ("--planner", "--planner=dqn") or
                                                       (i and args[i - 1] == "--planner"))]
        cfg = cli.parse(PlannerTrainConfig, args, description=__doc__)
    else:
        cfg = cli.parse(FixedPlannerArgs, args, description=FIXED_DOC)
    try:
        cfg = validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    try:
        if isinstance(cfg, FixedPlannerConfig):
            line = evaluate_fixed_planner(cfg)
        else:
            from jaxhrl.planner.training import train  # imports JAX: after validation, so errors are fast

            line = cli.run_trainer(train, cfg)
    except sqlite3.DatabaseError as err:  # a damaged cache is rebuilt at start-up; this is later damage
        label_file = BOT_LABEL_FILE if getattr(cfg, "teacher", None) == "bot" else LABEL_FILE
        cli.fail(f"{cfg.run_dir / label_file} is damaged ({err}); move it aside to start a new label cache")
    except ForeignLabels as err:
        cli.fail(str(err))
    return cli.print_line(line)


if __name__ == "__main__":
    main()
