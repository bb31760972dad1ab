"""N MiniGrid envs stepped in a host loop, with same-step auto-reset and per-episode seeds."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxhrl import envs
from jaxhrl.envs import SkillObs


class StepResult(NamedTuple):
    obs: SkillObs  # next observations; the reset observation where an episode ended
    reward: np.ndarray  # [N] float32
    terminated: np.ndarray  # [N] bool: success/failure, no bootstrap
    truncated: np.ndarray  # [N] bool: time limit, bootstrap from final_obs
    final_obs: SkillObs  # the last observation of episodes that ended this step (else = obs)


class VecEnv:
    """Steps ``num_envs`` envs of one id; episode seeds come from `seed_fn(env, episode)`.

    Unlike gymnasium 1.x's default (``NEXT_STEP``) auto-reset, an env that ends an episode is
    reset inside the same `step`, so every returned observation is one the agent acts on.
    """

    def __init__(self, env_id: str, num_envs: int, seed_fn, view_size: int = 11, episodes=None):
        self.envs = [envs.make_env(env_id, view_size) for _ in range(num_envs)]
        self.seed_fn = seed_fn
        # episodes[i] counts the episodes env i has started: with seed_fn it fixes the next level.
        self.episodes = np.zeros(num_envs, np.int64) if episodes is None else np.array(episodes)
        self.missions = [""] * num_envs
        view = view_size
        self._image = np.zeros((num_envs, view, view, 3), np.uint8)
        self._tokens = np.zeros((num_envs, envs.vocab.MAX_MISSION_LEN), np.int32)
        self._mask = np.zeros((num_envs, envs.vocab.MAX_MISSION_LEN), bool)

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    def _write(self, i: int, obs: dict) -> None:
        self._image[i] = obs["image"]
        if obs["mission"] != self.missions[i]:
            self.missions[i] = obs["mission"]
            self._tokens[i], self._mask[i] = envs.tokenize_mission(obs["mission"])

    def _reset_one(self, i: int) -> dict:
        obs = envs.quiet_reset(self.envs[i], self.seed_fn(i, int(self.episodes[i])))
        self.episodes[i] += 1
        return obs

    def _snapshot(self) -> SkillObs:
        return SkillObs(self._image.copy(), self._tokens.copy(), self._mask.copy())

    def reset(self) -> SkillObs:
        for i in range(self.num_envs):
            self._write(i, self._reset_one(i))
        return self._snapshot()

    def step(self, actions: np.ndarray) -> StepResult:
        n = self.num_envs
        reward = np.zeros(n, np.float32)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        final = None
        for i, env in enumerate(self.envs):
            obs, r, term, trunc, _ = env.step(int(actions[i]))
            reward[i], terminated[i], truncated[i] = r, term, trunc
            if term or trunc:
                if final is None:  # copy-on-write: most steps end no episode
                    final = self._snapshot()
                final.image[i] = obs["image"]  # same mission: the episode's own
                obs = self._reset_one(i)
            self._write(i, obs)
        obs = self._snapshot()
        return StepResult(obs, reward, terminated, truncated, obs if final is None else final)
