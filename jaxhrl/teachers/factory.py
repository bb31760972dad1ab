"""Teachers and their backends by name, built from a run's configuration."""

from __future__ import annotations

import os
import pathlib

from jaxhrl.teachers.backends import EmbeddedBackend, HumanBackend, OpenAIBackend
from jaxhrl.teachers.base import BOT_LABEL_FILE
from jaxhrl.teachers.bot import BotTeacher
from jaxhrl.teachers.cache import DB_NAME, LLMTeacher
from jaxhrl.teachers.llm_config import LLMConfig
from jaxhrl.teachers.mission import make_mission_teacher
from jaxhrl.teachers.scoring import ScoringBackend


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


def make_backend(kind: str, **options):
    """``embedded`` (grammar sampling) | ``score`` (embedded, candidate scoring) | ``openai`` | ``human`` -> a
    backend; options go to its constructor."""
    makers = {"embedded": EmbeddedBackend, "score": ScoringBackend, "openai": OpenAIBackend, "human": HumanBackend}
    if kind not in makers:
        raise ValueError(f"unknown teacher backend {kind!r}; choose one of {', '.join(makers)}")
    return makers[kind](**options)


def make_llm_teacher(run_dir: str, backend: str = "embedded", config: LLMConfig = LLMConfig(),
                     label_path: str | None = None, **backend_options) -> LLMTeacher:
    """The LLM teacher of a run: labels in ``run_dir/llm_labels.sqlite`` (or ``label_path``).

    ``backend``: ``embedded`` (options: model_path, n_threads, max_tokens; ``config.decode``
    picks scoring or grammar sampling), ``openai`` (base_url,
    model, structured, api_key_env, max_tokens; the request timeout is ``config.timeout``) or
    ``human`` (render_dir)."""
    if backend == "openai":
        backend_options.setdefault("timeout", config.timeout)
    if backend == "embedded" and config.decode == "score":
        backend = "score"
    os.makedirs(run_dir, exist_ok=True)
    return LLMTeacher(make_backend(backend, **backend_options), label_path or os.path.join(run_dir, DB_NAME),
                      config)
