"""Skill levels that start where the planner commands skills: mid-episode states of the test levels.

A reset generates the test level itself (BabyAI-GoToImpUnlock, UnblockPickup or GoToObjMazeOpen,
from the episode's seed), lets the BabyAI bot play the level's own mission for a random number of
steps (0 to ``max_prefix``; the bot opens doors, fetches keys, moves blockers and carries objects
on its way), then poses a random goal of the skill that is achievable from the state reached and
not yet achieved (`reachability.achievable_goals`). The skill's episode starts there, with its
own time limit (``max_steps``, the commanded benchmark's budget). So the skill trains on closed and
open doors, goals in other rooms, and the agent already carrying something (a pickup goal then
needs a drop first, as the bot does). Training seeds only: evaluation seeds stay held out, as for
every level (`envs.eval_seed`).

Registered as ``JaxHRL-{Skill}-Midway-{Level}-T{max_steps}-v0``, e.g.
``JaxHRL-Pickup-Midway-UnblockPickup-T128-v0``.
"""

from __future__ import annotations

import gymnasium as gym
from minigrid.envs.babyai.goto import GoTo, GoToImpUnlock
from minigrid.envs.babyai.pickup import UnblockPickup

from jaxhrl.env import grammar, verifiers
from jaxhrl.env.bot import BotTimeout, FastBabyAIBot, time_limit
from jaxhrl.env.levels import GrammarInstr
from jaxhrl.env.reachability import achievable_goals

# name -> (class, constructor arguments, the skills the level can need): the three test levels as
# BabyAI registers them. UnblockPickup has no locked door; GoToObjMazeOpen has every door open.
TEST_LEVELS = {
    "GoToImpUnlock": (GoToImpUnlock, {}, ("goto", "open", "pickup", "unlock")),
    "UnblockPickup": (UnblockPickup, {}, ("goto", "open", "pickup")),
    "GoToObjMazeOpen": (GoTo, {"num_dists": 1, "doors_open": True}, ("goto", "pickup")),
}
MAX_REDRAWS = 100  # levels drawn at most for one reset before giving up (a bug, not bad luck)
MAX_PREFIX = 60  # bot steps at most before the skill starts (the commanded benchmark's range)
BOT_BUDGET_S = 5.0  # for the whole prefix: the bot's replan can loop forever on some seeds


def _no_observation():
    return None


def _midway_class(base):
    class Midway(base):
        skip_prefix_obs = True  # False: the prefix's steps compute their observations (a test compares)

        def __init__(self, skill: str, max_steps: int = 128, max_prefix: int = MAX_PREFIX, **kwargs):
            self.skill, self.option_steps, self.max_prefix = skill, max_steps, max_prefix
            super().__init__(**kwargs)

        def reset(self, *, seed=None, options=None):
            goals = []
            for _ in range(MAX_REDRAWS):  # a redraw continues the seeded RNG: one level per seed
                super().reset(seed=seed, options=options)
                seed = None
                self.max_steps = 4 * self.room_size**2 * self.num_rows * self.num_cols  # the level's own
                goals = self._play_prefix(self._rand_int(0, self.max_prefix + 1))
                if goals:
                    break
            else:
                raise RuntimeError(f"{type(self).__name__}: no achievable {self.skill} goal in {MAX_REDRAWS} levels")
            choice = grammar.CHOICES[self._rand_elem(goals)]
            self.instrs = GrammarInstr(choice)
            self.instrs.reset_verifier(self)
            self.mission = choice.text
            self.step_count, self.max_steps = 0, self.option_steps
            return self.gen_obs(), {}

        def _play_prefix(self, steps: int) -> list[int]:
            """The bot plays ``steps`` steps of the mission; the skill's goals open then (none if
            the episode ended)."""
            if self.skip_prefix_obs:
                # No one reads the observations of the prefix's steps (the bot computes its own
                # view), and computing them is a third of a reset: skipped, the state is the same.
                self.gen_obs = _no_observation
            try:
                with time_limit(BOT_BUDGET_S):
                    bot = FastBabyAIBot(self)
                    for _ in range(steps):
                        _, _, terminated, truncated, _ = self.step(bot.replan())
                        if terminated or truncated:
                            return []
            except BotTimeout:
                pass  # keep the state reached so far
            except Exception:  # noqa: BLE001 - the bot asserts on some states; keep the state too
                pass
            finally:
                self.__dict__.pop("gen_obs", None)
            return [g for g in achievable_goals(self, self.skill) if not verifiers.achieved(self, g)]

    Midway.__name__ = Midway.__qualname__ = f"Midway{base.__name__}"
    return Midway


def env_id(skill: str, level: str, max_steps: int = 128) -> str:
    return f"JaxHRL-{skill.capitalize()}-Midway-{level}-T{max_steps}-v0"


for _level, (_base, _kwargs, _skills) in TEST_LEVELS.items():
    _cls = _midway_class(_base)
    for _skill in _skills:
        if env_id(_skill, _level) not in gym.registry:
            gym.register(id=env_id(_skill, _level), entry_point=_cls, kwargs={"skill": _skill, **_kwargs})
