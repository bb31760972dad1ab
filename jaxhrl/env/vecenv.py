"""N MiniGrid envs stepped in a host loop, with same-step auto-reset and per-episode seeds."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxhrl.env import envs, fast_obs, fast_reset, vocab
from jaxhrl.env.envs import SkillObs


class StepResult(NamedTuple):
    obs: SkillObs  # next observations; the reset observation where an episode ended
    reward: np.ndarray  # [N] float32
    terminated: np.ndarray  # [N] bool: success/failure, no bootstrap
    truncated: np.ndarray  # [N] bool: time limit, bootstrap from final_obs
    final_obs: SkillObs  # where an episode ended: its last observation (elsewhere: = obs)
    episode_return: np.ndarray  # [N] float64: where an episode ended, its undiscounted return
    episode_length: np.ndarray  # [N] int64: where an episode ended, its number of steps


def _no_image_obs(env):
    """Stands in for ``env.gen_obs`` on the fast path: the image is built in a batch instead."""
    return {"image": None, "direction": env.agent_dir, "mission": env.mission}


class VecEnv:
    """Steps ``num_envs`` envs of one id; episode seeds come from ``seed_fn(env_index, episode)``.

    Unlike gymnasium 1.x's default (``NEXT_STEP``) auto-reset, an env that ends an episode is
    reset inside the same `step`, so every returned observation is one the agent acts on.
    With ``fast=True`` (default) views come from `fast_obs.GridCache`, bit-identical to minigrid's;
    an env class it does not know falls back to minigrid's own code (logged once).
    """

    def __init__(self, env_id: str, num_envs: int, seed_fn, view_size: int = 11, episodes=None,
                 fast: bool = True, keep_final_grids: bool = False, obs: str = "view"):
        if obs not in ("view", "full", "grid"):
            raise ValueError(f"obs must be 'view', 'full' or 'grid', got {obs!r}")
        # With obs "grid", view_size is the canvas; the envs keep minigrid's own view (unused).
        agent_view = envs.DEFAULT_VIEW if obs == "grid" else view_size
        self.envs = [envs.make_env(env_id, agent_view) for _ in range(num_envs)]
        # obs "full": images are `envs.full_image` (FullyObsWrapper style, [W, H, 3]) instead of views;
        # obs "grid": `envs.grid_image`, the whole grid padded to view_size x view_size.
        self.obs = obs
        self.seed_fn = seed_fn
        # episodes[i] counts the episodes env i has started: with seed_fn it fixes the next level.
        self.episodes = np.zeros(num_envs, np.int64) if episodes is None else np.array(episodes)
        self.missions = [""] * num_envs
        self.fast = fast and fast_obs.supports(self.envs[0])
        if fast and not self.fast:
            fast_obs.warn_fallback(env_id)
        self.cache = fast_obs.GridCache(self.envs, agent_view) if self.fast else None
        if self.fast:
            for env in self.envs:  # an instance attribute: minigrid's step/reset call self.gen_obs()
                env.gen_obs = _no_image_obs.__get__(env)
                fast_reset.install(env)
        self.view_size = view_size
        shape = (self.envs[0].width, self.envs[0].height) if obs == "full" else (view_size, view_size)
        self._image = np.zeros((num_envs, *shape, 3), np.uint8)
        self._tokens = np.zeros((num_envs, vocab.MAX_MISSION_LEN), np.int32)
        self._mask = np.zeros((num_envs, vocab.MAX_MISSION_LEN), bool)
        # With keep_final_grids, `step` leaves the full grid of every env whose episode just ended
        # (before its reset) in final_grids: the planner bootstraps truncated options from it.
        self.keep_final_grids = keep_final_grids
        self.final_grids: dict[int, np.ndarray] = {}
        self._return = np.zeros(num_envs, np.float64)  # of the episode each env is playing
        self._length = np.zeros(num_envs, np.int64)

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    def _set_mission(self, i: int, mission: str) -> None:
        if mission != self.missions[i]:
            self.missions[i] = mission
            self._tokens[i], self._mask[i] = envs.tokenize_mission(mission)

    def _reset_one(self, i: int) -> dict:
        obs = envs.quiet_reset(self.envs[i], self.seed_fn(i, int(self.episodes[i])))
        self.episodes[i] += 1
        if self.fast:
            self.cache.reset(i)
        return obs

    def _snapshot(self) -> SkillObs:
        return SkillObs(self._image.copy(), self._tokens.copy(), self._mask.copy())

    def reset(self) -> SkillObs:
        self._return[:], self._length[:] = 0.0, 0
        for i in range(self.num_envs):
            obs = self._reset_one(i)
            self._set_mission(i, obs["mission"])
            if not self.fast:
                self._image[i] = self._slow_image(i, obs)
        if self.fast:
            self._image[:] = self._fast_images()
        return self._snapshot()

    def step(self, actions: np.ndarray) -> StepResult:
        n = self.num_envs
        reward = np.zeros(n, np.float32)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        last_obs = [None] * n
        for i, env in enumerate(self.envs):
            action = int(actions[i])
            last_obs[i], reward[i], terminated[i], truncated[i], _ = env.step(action)
            if self.fast and action in fast_obs.GRID_CHANGING_ACTIONS:
                self.cache.refresh_front(i)
        ended = np.flatnonzero(terminated | truncated)
        self._return += reward
        self._length += 1
        episode_return, episode_length = self._return.copy(), self._length.copy()
        self._return[ended], self._length[ended] = 0.0, 0
        if self.fast:
            self._image[:] = self._fast_images()
        else:
            for i in range(n):
                self._image[i] = self._slow_image(i, last_obs[i])
        final = self._snapshot() if len(ended) else None  # the ended episodes' last frames
        if self.keep_final_grids:
            self.final_grids = {int(i): self.full_grid(i) for i in ended}
        for i in ended:
            obs = self._reset_one(i)
            self._set_mission(i, obs["mission"])
            if not self.fast:
                self._image[i] = self._slow_image(i, obs)
        if self.fast and len(ended):
            self._image[ended] = self._fast_images(ended)
        obs = self._snapshot()
        return StepResult(obs, reward, terminated, truncated, obs if final is None else final,
                          episode_return, episode_length)

    def _slow_image(self, i: int, obs: dict) -> np.ndarray:
        if self.obs == "grid":
            return envs.grid_image(self.envs[i], self.view_size)
        return envs.full_image(self.envs[i]) if self.obs == "full" else obs["image"]

    def _fast_images(self, index=None) -> np.ndarray:
        if self.obs == "view":
            return self.cache.views(index)
        index = range(self.num_envs) if index is None else index
        if self.obs == "grid":
            return np.stack([envs.grid_image(self.envs[i], self.view_size, self.cache.full_grid(i)) for i in index])
        return np.stack([envs.full_image(self.envs[i], self.cache.full_grid(i)) for i in index])

    def full_grid(self, i: int) -> np.ndarray:
        """Full observation of env i, as `envs.full_grid` (from the cache on the fast path)."""
        if not self.fast:
            return envs.full_grid(self.envs[i])
        return envs.full_grid(self.envs[i], encoded=self.cache.full_grid(i))
