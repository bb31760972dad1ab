"""Options (SMDP) over the 48 choices: N envs, each running the frozen skill of its current choice.

An option starts when the planner picks a choice for an env; the skill then runs with a fresh
LSTM state, one primitive frame per `OptionRunner.step`, until

* the choice's subgoal verifier holds,
* the skill emits ``done``, if ``end_on_done`` (that frame is still executed: minigrid counts it).
  Off by default: our skills were trained where ``done`` is a no-op, so they emit it at random
  (a few % of frames) and ending options on it cut most of them short (measured in the tests),
* ``max_option_frames`` frames have passed, or
* the episode ends (terminated, or truncated at the level's ``max_steps``).

Each ended option is one planner transition (`OptionEnd`): the planner observation where it
started, the choice, ``sum_t gamma^t r_t`` over its k frames, ``gamma^k``, terminated vs truncated
(a truncated option bootstraps from the episode's final state) and k.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxhrl.env import envs, grammar, verifiers
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.planner.timing import Stopwatch
from jaxhrl.planner.transitions import OptionEnd, PlannerObs, stack
from jaxhrl.skills.frozen import SkillSet

DONE_ACTION = 6


def _object_and_colour_ids():
    from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

    kinds = np.array([OBJECT_TO_IDX[c.type] for c in grammar.CHOICES])
    colours = np.array([COLOR_TO_IDX[c.color] for c in grammar.CHOICES])
    return kinds, colours


_CHOICE_KIND, _CHOICE_COLOUR = _object_and_colour_ids()


def present_choices(grid: np.ndarray) -> np.ndarray:
    """[48] bool: the object or door a choice names lies on the grid (the carried one does not:
    there is nothing to go to or pick up). All True if nothing matches, so a level outside the
    grammar still has choices."""
    present = np.zeros((16, 16), bool)  # [object id, colour id]
    present[grid[..., 0].ravel(), grid[..., 1].ravel()] = True
    valid = present[_CHOICE_KIND, _CHOICE_COLOUR]
    return valid if valid.any() else np.ones_like(valid)


def unachieved_choices(env, valid: np.ndarray) -> np.ndarray:
    """``valid`` without the choices whose subgoal already holds in ``env`` (unchanged if that
    would leave none)."""
    out = valid & ~np.array([verifiers.achieved(env, c) for c in range(len(valid))])
    return out if out.any() else valid


class OptionRunner:
    """Steps N envs of one level; `pending()` lists the envs that wait for a choice."""

    def __init__(self, vec: VecEnv, skills: SkillSet, skill_params, max_option_frames: int,
                 gamma: float, key, greedy_skills: bool = False, end_on_done: bool = False,
                 mask_achieved: bool = False, stopwatch=None):
        self.vec, self.skills, self.skill_params = vec, skills, skill_params
        self.stopwatch = Stopwatch() if stopwatch is None else stopwatch
        self.mask_achieved = mask_achieved
        self.max_option_frames, self.gamma, self.key = max_option_frames, gamma, key
        self.greedy = jnp.asarray(greedy_skills)
        self.end_on_done = end_on_done
        n = vec.num_envs
        self.choice = np.full(n, -1, np.int32)
        self.start: list[PlannerObs | None] = [None] * n
        self.reward = np.zeros(n, np.float64)
        self.scale = np.ones(n, np.float64)  # gamma^t within the current option
        self.frames = np.zeros(n, np.int64)
        self.carry = skills.initial_carry(n)
        self.reset = np.ones(n, bool)
        self.skill_obs = vec.reset()
        self.current = [self._observe(i) for i in range(n)]

    def _observe(self, i: int, grid=None) -> PlannerObs:
        grid = self.vec.full_grid(i) if grid is None else grid
        env = self.vec.envs[i]
        tokens, mask = envs.tokenize_mission(env.mission)
        valid = present_choices(grid)
        if self.mask_achieved:
            valid = unachieved_choices(env, valid)
        return PlannerObs(grid, tokens, mask, valid)

    def pending(self) -> np.ndarray:
        return np.flatnonzero(self.choice < 0)

    def observations(self, idx) -> PlannerObs:
        return stack([self.current[i] for i in idx])

    def set_choices(self, idx, choices) -> None:
        for i, c in zip(idx, choices):
            self.choice[i] = int(c)
            self.start[i] = self.current[i]
            self.reward[i], self.scale[i], self.frames[i] = 0.0, 1.0, 0
            self.reset[i] = True  # a fresh skill LSTM state for every option

    def step(self) -> list[OptionEnd]:
        """One primitive frame in every env (all must have a choice); the options that ended."""
        assert (self.choice >= 0).all(), "every env needs a choice before stepping"
        self.last_choice = self.choice.copy()  # what each env ran this frame (for GIF captions)
        with self.stopwatch.part("skill_act"):
            action, self.carry, self.key = self.skills.act(
                self.skill_params, self.carry, self.skill_obs.image, self.choice, self.reset, self.key, self.greedy)
            action = np.asarray(action)
        with self.stopwatch.part("env_step"):
            step = self.vec.step(action)
        with self.stopwatch.part("option_ends"):
            return self._option_ends(step, action)

    def _option_ends(self, step, action) -> list[OptionEnd]:
        self.skill_obs = step.obs
        self.reset[:] = False
        self.reward += self.scale * step.reward
        self.scale *= self.gamma
        self.frames += 1
        ended = []
        for i in range(self.vec.num_envs):
            episode_over = bool(step.terminated[i] or step.truncated[i])
            # An ended episode's env is already reset: its success stands in for the verifier.
            achieved = (envs.success(step.reward[i], step.terminated[i]) if episode_over
                        else verifiers.achieved(self.vec.envs[i], int(self.choice[i])))
            if not (episode_over or achieved or (self.end_on_done and action[i] == DONE_ACTION)
                    or self.frames[i] >= self.max_option_frames):
                continue
            if step.truncated[i]:  # bootstrap from the final state, with that episode's mission
                start = self.start[i]
                grid = self.vec.final_grids[i]
                next_obs = PlannerObs(grid, start.tokens, start.mask, present_choices(grid))
            else:
                next_obs = None
            self.current[i] = self._observe(i)  # the next option starts here (a new episode if over)
            ended.append(OptionEnd(
                i, self.start[i], int(self.choice[i]), float(self.reward[i]), float(self.scale[i]),
                self.current[i] if next_obs is None else next_obs, bool(step.terminated[i]),
                bool(step.truncated[i]), int(self.frames[i]), achieved,
                float(step.episode_return[i]) if episode_over else 0.0,
                envs.success(step.reward[i], step.terminated[i])))
            self.choice[i] = -1
        return ended
