"""A run's teacher by name, built from its configuration."""

from __future__ import annotations

import pathlib

from jaxhrl.teachers.base import BOT_LABEL_FILE
from jaxhrl.teachers.bot import BotTeacher
from jaxhrl.teachers.cache import LLMConfig, make_llm_teacher
from jaxhrl.teachers.mission import make_mission_teacher


def make_teacher(kind: str, llm: LLMConfig, run_dir: pathlib.Path, bot_accuracy: float = 1.0, seed: int = 0):
    """The teacher ``kind``: None, the mission's own goal (`teachers.mission`), the bot oracle
    (right with probability ``bot_accuracy``, otherwise a random goal seeded by ``seed``), or the
    LLM (or a human, through the same label cache), with its labels kept in ``run_dir``."""
    if kind == "none":
        return None
    if kind == "mission":
        return make_mission_teacher(run_dir)
    if kind == "bot":
        pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
        return BotTeacher(accuracy=bot_accuracy, seed=seed, label_path=str(pathlib.Path(run_dir) / BOT_LABEL_FILE))
    if kind == "human":
        return make_llm_teacher(str(run_dir), "human", llm, render_dir=str(run_dir / "human"))
    if llm.backend == "openai":
        return make_llm_teacher(str(run_dir), "openai", llm, base_url=llm.base_url, model=llm.model,
                                structured=llm.structured, api_key_env=llm.api_key_env)
    return make_llm_teacher(str(run_dir), "embedded", llm, n_threads=llm.threads, model_path=llm.model_path)
