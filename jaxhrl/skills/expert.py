"""The BabyAI bot as the expert of a skill's imitation warm start (DAgger): an action per step.

One bot per env, built at each episode start from a stock BabyAI instruction equal to the level's
grammar goal (the bot only understands GoTo/Pickup/Open; "unlock the D door" is "open the D door",
which the bot does by fetching D's key first). The bot keeps its own map of what the agent has
seen (the same 11x11 view the skill gets), so its exploration is something a recurrent policy
can imitate. It is told the action actually taken (``replan(taken)``), which is how it follows a
learner that deviates from its advice.

Failures are counted, not fatal: the bot asserts on some states, gives up after a box was
opened, and its ``replan`` loops forever on some seeds (a SIGALRM guard cuts it off). After a
failure a fresh bot is built that knows the whole region reachable without passing a locked door
(as `bot_oracle.bot_choice` does); after ``max_failures`` in one episode the episode goes
unlabelled (-1) and the learner drives it.
"""

from __future__ import annotations

import functools

import numpy as np
from minigrid.envs.babyai.core.verifier import GoToInstr, ObjDesc, OpenInstr, PickupInstr
from minigrid.utils.baby_ai_bot import BabyAIBot

from jaxhrl.env import route
from jaxhrl.env.bot import BotTimeout, FastBabyAIBot, time_limit
from jaxhrl.env.reachability import known_region

_STOCK = {"goto": GoToInstr, "pickup": PickupInstr, "open": OpenInstr, "unlock": OpenInstr}


def make_bot(env, knows_region: bool = False, bot_class=FastBabyAIBot) -> BabyAIBot:
    """A bot for ``env``'s grammar goal (``env.instrs.choice``, see `levels.GrammarInstr`)."""
    u = env.unwrapped
    own = u.instrs
    stock = _STOCK[own.choice.skill](ObjDesc(own.choice.type, own.choice.color))
    stock.reset_verifier(u)
    if own.choice.skill in ("open", "unlock"):
        _keep_meant_doors(stock.desc, own.choice.skill)
    u.instrs = stock  # the bot reads the instruction only when it is built
    try:
        bot = bot_class(u)
    finally:
        u.instrs = own
    if knows_region:
        bot.vis_mask[:] = known_region(u)
        bot.doors_passable = True  # it knows what lies behind closed doors: it plans through them
    return bot


def _keep_meant_doors(desc: ObjDesc, skill: str) -> None:
    """Narrow the bot's candidate doors to those the goal names (as `route.goal_doors`): unlock
    means a locked door of the colour while one is left, open one that is not locked. The bot
    heads for the closest candidate, which would otherwise often be a closed door of the locked
    door's colour."""
    meant = [i for i, door in enumerate(desc.obj_set) if door.is_locked == (skill == "unlock")]
    if meant:
        desc.obj_set = [desc.obj_set[i] for i in meant]
        desc.obj_poss = [desc.obj_poss[i] for i in meant]


class BotExpert:
    """Labels every env's current state with the bot's action, and says which envs it drives.

    ``fraction``: the probability that the bot drives an episode (drawn at each episode start);
    the training loop anneals it. Call `advise` once per step, before acting, with the actions
    taken at the previous step.
    """

    def __init__(self, envs, seed: int, time_limit_s: float = 0.5, max_failures: int = 2, cache=None,
                 knows_region: bool = False):
        """``cache``: the VecEnv's `fast_obs.GridCache`, if any: the bots then take what the agent
        sees from it (the same cells; a third of the bot's time was its own gen_obs_grid).
        ``knows_region``: every bot starts knowing the whole region reachable without passing a
        locked door (for a policy that sees the full grid: nothing is left to explore)."""
        n = len(envs)
        self.envs, self.time_limit_s, self.max_failures = envs, time_limit_s, max_failures
        self.knows_region = knows_region
        self.cache = cache
        self.fraction = 1.0
        self.rng = np.random.default_rng(seed)
        self.bots: list[BabyAIBot | None] = [None] * n
        self.failures = np.zeros(n, np.int64)  # in the episode each env is playing
        self.drives = np.zeros(n, bool)
        self.counts = {"labels": 0, "unlabelled": 0, "failures": 0}

    def advise(self, reset: np.ndarray, taken: np.ndarray) -> np.ndarray:
        """[N] int32 bot actions for the current states (-1: none); ``reset``: episodes that just
        started (their bots are rebuilt), ``taken``: the previous step's actions (elsewhere)."""
        labels = np.full(len(self.envs), -1, np.int32)
        for i, env in enumerate(self.envs):
            if reset[i]:
                self.bots[i], self.failures[i] = None, 0
                self.drives[i] = self.rng.random() < self.fraction
            labels[i] = self._label(i, env, None if reset[i] or self.bots[i] is None else int(taken[i]))
        self.counts["labels"] += int((labels >= 0).sum())
        self.counts["unlabelled"] += int((labels < 0).sum())
        return labels

    def _label(self, i: int, env, taken: int | None) -> int:
        if self.failures[i] >= self.max_failures:
            return -1
        try:
            with time_limit(self.time_limit_s):
                if self.bots[i] is None:
                    self.bots[i] = make_bot(env, knows_region=self.knows_region or self.failures[i] > 0)
                    if self.cache is not None:
                        self.bots[i]._process_obs = functools.partial(self._mark_seen, self.bots[i], i)
                return int(self.bots[i].replan(taken))
        except (BotTimeout, Exception):  # noqa: B014 - BotTimeout is a BaseException on purpose
            self.counts["failures"] += 1
            self.failures[i] += 1
            self.bots[i] = None
            if self.failures[i] >= self.max_failures:
                self.drives[i] = False
            return -1

    def _mark_seen(self, bot: BabyAIBot, i: int) -> None:
        """``BabyAIBot._process_obs`` from the cache: mark the cells the agent sees as explored."""
        xs, ys = self.cache.seen_cells(i)
        bot.vis_mask[xs, ys] = True

    def stats(self) -> dict[str, float]:
        total = max(self.counts["labels"] + self.counts["unlabelled"], 1)
        return {"imitation/expert_fraction": self.fraction,
                "imitation/labelled": self.counts["labels"] / total,
                "imitation/bot_failures": float(self.counts["failures"])}


_UNSET = object()


class RouteExpert:
    """`BotExpert`'s interface over `route.action`: the shortest-route expert, for policies that
    see the whole grid (its labels are a function of the state, so they need no per-env bot and
    are never abandoned). ``cache``: the VecEnv's `fast_obs.GridCache`, whose encoded grids it reads."""

    def __init__(self, envs, seed: int, cache=None):
        self.envs, self.cache = envs, cache
        self.fraction = 1.0
        self.rng = np.random.default_rng(seed)
        self.routes = [route.RouteCache() for _ in envs]
        self.goals: list = [_UNSET] * len(envs)  # each env's goal index (None: not a grammar goal, no label)
        self.drives = np.zeros(len(envs), bool)
        self.counts = {"labels": 0, "unlabelled": 0}

    def advise(self, reset: np.ndarray, taken: np.ndarray) -> np.ndarray:
        labels = np.full(len(self.envs), -1, np.int32)
        for i, env in enumerate(self.envs):
            if reset[i]:
                self.drives[i] = self.rng.random() < self.fraction
            if reset[i] or self.goals[i] is _UNSET:
                self.goals[i] = route.goal_of(env)
            if self.goals[i] is not None:
                grid = None if self.cache is None else self.cache.full_grid(i)
                labels[i] = route.env_action(env, self.goals[i], grid, self.routes[i])
        self.counts["labels"] += int((labels >= 0).sum())
        self.counts["unlabelled"] += int((labels < 0).sum())
        return labels

    def stats(self) -> dict[str, float]:
        total = max(self.counts["labels"] + self.counts["unlabelled"], 1)
        return {"imitation/expert_fraction": self.fraction, "imitation/labelled": self.counts["labels"] / total}


def make_expert(kind: str, envs, seed: int, cache, knows_region: bool, time_limit_s: float = 0.5):
    """The imitation expert ``kind`` ("bot": `BotExpert`, "route": `RouteExpert`)."""
    if kind == "route":
        return RouteExpert(envs, seed, cache)
    return BotExpert(envs, seed=seed, time_limit_s=time_limit_s, cache=None if knows_region else cache,
                     knows_region=knows_region)
