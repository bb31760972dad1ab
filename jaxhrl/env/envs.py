"""MiniGrid/BabyAI environments on the host: construction, observations, seeding.

Skill observation: the egocentric ``view x view`` partial view as minigrid encodes it (object,
colour, state ids, with minigrid's own occlusion since ``see_through_walls`` is False), plus the
mission as fixed-vocabulary tokens. Planner/baseline observation: `full_grid`, any grid size.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import io
from typing import NamedTuple

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid and BabyAI ids)
import numpy as np

from jaxhrl.env import fast_reset, vocab
from jaxhrl.env import levels, midway  # noqa: F401  (register the JaxHRL-* ids)

# Evaluation episodes use seeds at or above this; training seeds are drawn below it, so the two
# sets of generated levels never share a seed.
EVAL_SEED_BASE = 2**31
FULL_GRID_CHANNELS = 6
DEFAULT_VIEW = 7  # minigrid's agent_view_size
AGENT_CELL = (10, 0)  # minigrid's OBJECT_TO_IDX["agent"], COLOR_TO_IDX["red"]: FullyObsWrapper's agent cell


class SkillObs(NamedTuple):
    """A batch of skill observations (host numpy)."""

    image: np.ndarray  # [N, V, V, 3] uint8, indexed [x, y] like minigrid's encode
    tokens: np.ndarray  # [N, MAX_MISSION_LEN] int32
    mask: np.ndarray  # [N, MAX_MISSION_LEN] bool


def check_env_id(env_id: str) -> None:
    """Raise ValueError with a helpful message for an id gymnasium does not know."""
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise ValueError(f"unknown environment id {env_id!r}{hint}")


def make_env(env_id: str, view_size: int = 11):
    """The unwrapped MiniGrid env with an odd ``view_size`` egocentric view.

    Unwrapped on purpose: gymnasium's checker wrappers only add per-step cost, and minigrid
    itself handles ``max_steps`` truncation.
    """
    check_env_id(env_id)
    if view_size < 3 or view_size % 2 == 0:
        raise ValueError(f"view size must be odd and >= 3, got {view_size}")
    env = gym.make(env_id).unwrapped
    env.agent_view_size = view_size  # what minigrid.wrappers.ViewSizeWrapper does
    env.observation_space["image"] = gym.spaces.Box(0, 255, (view_size, view_size, 3), np.uint8)
    return env


def quiet_reset(env, seed: int):
    """``env.reset(seed=seed)`` without BabyAI's "Sampling rejected" prints on stdout."""
    with contextlib.redirect_stdout(io.StringIO()):
        obs, _ = env.reset(seed=int(seed))
    return obs


@functools.lru_cache(maxsize=4096)
def tokenize_mission(mission: str) -> tuple[np.ndarray, np.ndarray]:
    tokens, mask = vocab.tokenize(mission)
    tokens.flags.writeable = mask.flags.writeable = False  # shared cache entries
    return tokens, mask


def train_seed(seed: int, env_index: int, episode: int, stream: int = 0) -> int:
    """Deterministic seed of a training episode, always below EVAL_SEED_BASE.

    ``stream`` separates the seeds of different levels trained in one run (the curriculum)."""
    state = np.random.SeedSequence([seed, stream, env_index, episode]).generate_state(1)[0]
    return int(state) % EVAL_SEED_BASE


def eval_seed(episode: int) -> int:
    """Held-out seed of evaluation episode ``episode`` (the same set for every run)."""
    return EVAL_SEED_BASE + episode


def success(reward: float, terminated: bool) -> bool:
    """BabyAI/MiniGrid give a positive reward exactly when the mission is accomplished."""
    return bool(terminated and reward > 0)


def full_grid(env, encoded: np.ndarray | None = None) -> np.ndarray:
    """Full observation, uint8 [W, H, 6], lossless for any grid size and room layout.

    Channels 0-2: ``grid.encode()`` of every cell (what the cell holds, so an open door under
    the agent stays visible). Channel 3: 1 + agent direction at the agent cell, 0 elsewhere.
    Channels 4-5: type and colour ids of the carried object at the agent cell (type 0 = nothing).
    ``encoded``: ``grid.encode()`` if the caller has it already (the fast path's cache).
    """
    env = env.unwrapped
    out = np.zeros((env.width, env.height, FULL_GRID_CHANNELS), np.uint8)
    out[..., :3] = fast_reset.encode_grid(env.grid) if encoded is None else encoded
    x, y = env.agent_pos
    out[x, y, 3] = 1 + env.agent_dir
    if env.carrying is not None:
        out[x, y, 4:6] = env.carrying.encode()[:2]
    return out



def full_image(env, encoded: np.ndarray | None = None) -> np.ndarray:
    """The flat baselines' observation, uint8 [W, H, 3], equal to minigrid's ``FullyObsWrapper``:
    ``grid.encode()`` with the agent's cell overwritten by (agent, red, direction 0..3).

    Lossy where `full_grid` is not (the cell under the agent, what it carries), as in the paper.
    ``encoded``: ``grid.encode()`` if the caller has it already (the fast path's cache).
    """
    env = env.unwrapped
    out = fast_reset.encode_grid(env.grid) if encoded is None else encoded.copy()
    x, y = env.agent_pos
    out[x, y] = (*AGENT_CELL, env.agent_dir)
    return out


CARRIED_KINDS = {"key": 1, "ball": 2, "box": 3}  # what an agent can carry in BabyAI; 0: nothing
GRID_STATE_IDS = 4 * (1 + len(CARRIED_KINDS))  # ids of the agent cell's state in `grid_image`
_WALL_CELL = (2, 5, 0)  # OBJECT_TO_IDX["wall"], COLOR_TO_IDX["grey"]: what lies beyond the grid


def grid_image(env, canvas: int, encoded: np.ndarray | None = None) -> np.ndarray:
    """A skill's view of the whole grid, uint8 [canvas, canvas, 3]: ``grid.encode()`` padded with
    walls to ``canvas`` (any grid that fits), the agent's cell written as (agent, colour of what
    it carries, direction + 4 * `CARRIED_KINDS` of it). Three ids a cell like the egocentric view,
    so skills of either observation share one network and rollout layout; unlike `full_image` it
    keeps what is carried (a pickup goal while carrying needs a drop first).
    """
    env = env.unwrapped
    if env.width > canvas or env.height > canvas:
        raise ValueError(f"a {env.width}x{env.height} grid does not fit a {canvas}x{canvas} skill canvas")
    out = np.empty((canvas, canvas, 3), np.uint8)
    out[:] = _WALL_CELL
    out[: env.width, : env.height] = fast_reset.encode_grid(env.grid) if encoded is None else encoded
    x, y = env.agent_pos
    carried = env.carrying
    kind = 0 if carried is None else CARRIED_KINDS[carried.type]
    colour = 0 if carried is None else carried.encode()[1]
    out[x, y] = (AGENT_CELL[0], colour, env.agent_dir + 4 * kind)
    return out
