"""The BabyAI bot as a planner oracle: its current subgoal mapped to one of the 48 choices.

At a decision state a *fresh* `BabyAIBot` is built that knows every cell it can reach (the
planner sees the full grid too; see `bot_choice` for the details) and is given the parts of the
mission still to do (`remaining_parts`: a mission of several parts, "X, then Y", "X after you
Y", "X and Y", is followed by the level's own verifier, so a fresh bot does not restart from
its first part), then asked to `replan` once, under a wall-clock guard: its `replan` can loop
forever on some GoToImpUnlock seeds. Its subgoal stack is then read from the top (what it does
next) down, and the first subgoal that names a grammar object becomes the choice:

* go next to X, followed by Pickup   -> "pick up the X"
* go next to door D, followed by Open -> "unlock the D door" if D is locked, else "open the D door"
* Open, with door D in front          -> the same open/unlock rule
* Pickup, with X in front             -> "pick up the X"
* go next to X (ball, box or key)     -> "go to the X"

Subgoals with no choice (drop, close, explore, going to an empty cell) are skipped. If nothing in
the stack maps (the bot is done, failed or timed out), the oracle has no answer (None); the bot
*planner* then keeps its previous choice, or falls back to the nearest door that is closed or
locked and openable ("useful door"), documented in `BotPlanner.choose`.
"""

from __future__ import annotations

import hashlib

import numpy as np
from minigrid.envs.babyai.core.verifier import AfterInstr, AndInstr, BeforeInstr, ObjDesc, OpenInstr
from minigrid.utils import baby_ai_bot as bab

from jaxhrl.env import envs, grammar
from jaxhrl.env.bot import BotTimeout, FastBabyAIBot, time_limit
from jaxhrl.env.reachability import achievable_goals, known_region
from jaxhrl.teachers.immediate import ImmediateTeacher

BOT_TIME_LIMIT = 2.0  # seconds per decision: a replan takes ~20 ms, 10x more on a crowded CPU


def _target(bot, subgoal):
    """The grid object a GoNextTo subgoal is heading for (None for an empty cell)."""
    datum = subgoal.datum
    if isinstance(datum, ObjDesc):
        return bot._find_obj_pos(datum, subgoal.reason == "PutNext")[0]
    if hasattr(datum, "type"):  # a WorldObj
        return datum
    return bot.mission.unwrapped.grid.get(*np.asarray(datum))


def _door_choice(door):
    if door is None or door.type != "door" or door.color not in grammar.COLORS:
        return None
    return grammar.index("unlock" if door.is_locked else "open", door.color, "door")


def _object_choice(skill: str, obj):
    if obj is None or obj.type not in grammar.TYPES or obj.color not in grammar.COLORS:
        return None
    return grammar.index(skill, obj.color, obj.type)


def _on_the_way(bot, subgoal, door) -> bool:
    """An Open the bot pushed for a closed door on its path (not one the mission asks for): the
    skills open such doors on their way, so the choice is the goal below it."""
    planned = getattr(bot, "planned", None)
    return (planned is not None and not any(subgoal is s for s in planned) and door is not None
            and door.type == "door" and not door.is_open and not door.is_locked)


def choice_from_stack(bot) -> int | None:
    """Map the bot's subgoal stack (top = next) to a choice index, or None."""
    stack = bot.stack
    front = bot.mission.unwrapped.grid.get(*bot.mission.unwrapped.front_pos)
    for depth in range(len(stack) - 1, -1, -1):
        subgoal, below = stack[depth], stack[depth - 1] if depth else None
        if isinstance(subgoal, bab.OpenSubgoal):
            choice = None if _on_the_way(bot, subgoal, front) else _door_choice(front)
        elif isinstance(subgoal, bab.PickupSubgoal):
            choice = _object_choice("pickup", front)
        elif isinstance(subgoal, bab.GoNextToSubgoal) and subgoal.reason != "Explore":
            target = _target(bot, subgoal)
            if isinstance(below, bab.PickupSubgoal):
                choice = _object_choice("pickup", target)
            elif isinstance(below, bab.OpenSubgoal):
                choice = _door_choice(target)
            else:
                choice = _object_choice("goto", target)
        else:
            choice = None
        if choice is not None:
            return choice
    return None


def remaining_parts(instrs) -> list:
    """The action instructions of a mission still to do, in the order the bot takes them, read
    from the progress flags its verifier keeps (minigrid's `SeqInstr.verify`): "A, then B" is
    [A's rest, B] until A succeeds, then B's rest; "A after you B" the same with B first; "A and
    B" the parts not yet achieved, A first. Any other instruction is one part."""
    if isinstance(instrs, AndInstr):
        return [part for part, done in ((instrs.instr_a, _flag(instrs, "a")), (instrs.instr_b, _flag(instrs, "b")))
                if done != "success"]
    if isinstance(instrs, (BeforeInstr, AfterInstr)):
        first, first_done, then = ((instrs.instr_a, _flag(instrs, "a"), instrs.instr_b) if isinstance(instrs, BeforeInstr)
                                   else (instrs.instr_b, _flag(instrs, "b"), instrs.instr_a))
        # The second part is verified only once the first has succeeded: until then its flags
        # say nothing, and all of it is still to do.
        return remaining_parts(then) if first_done == "success" else remaining_parts(first) + _all_parts(then)
    return [instrs]


def _flag(instrs, part: str):
    """A part's verifier flag (False, as `reset_verifier` sets it, before any verify)."""
    return getattr(instrs, f"{part}_done", False)


def _all_parts(instrs) -> list:
    if isinstance(instrs, AndInstr):
        return [instrs.instr_a, instrs.instr_b]
    return [instrs]


def mission_progress(env) -> bytes:
    """What the verifier holds of a several-part mission's progress (empty for a one-part
    mission): the oracle's answer depends on it, so its state key does too."""
    flags = []

    def walk(instrs):
        if isinstance(instrs, (AndInstr, BeforeInstr, AfterInstr)):
            flags.append(f"{_flag(instrs, 'a')}/{_flag(instrs, 'b')}")
            walk(instrs.instr_a)
            walk(instrs.instr_b)

    walk(env.unwrapped.instrs)
    return ";".join(flags).encode()


def _named_doors(parts) -> list:
    """The doors the mission's remaining "open" parts may mean."""
    return [door for part in parts if isinstance(part, OpenInstr) for door in part.desc.obj_set]


def make_oracle_bot(env):
    """A bot knowing the reachable region, whose plan is the mission's remaining parts."""
    env = env.unwrapped
    bot = FastBabyAIBot(env)
    bot.stack = []
    for part in reversed(remaining_parts(env.instrs)):  # the stack's top is what comes next
        bot._process_instr(part)
    bot.planned = list(bot.stack)  # the mission's own subgoals (`_on_the_way` tells them apart)
    bot.vis_mask[:] = known_region(env)
    bot.doors_passable = True  # it plans through the closed doors the mission names
    return bot


def bot_choice(env, time_limit_s: float = BOT_TIME_LIMIT) -> int | None:
    """The oracle's choice for ``env``'s current state, or None (no mappable subgoal, bot error
    or timeout). The env is not stepped; the bot only reads it.

    The bot plans as if it had explored everything it can reach and as if every closed, unlocked
    door were open (they are opened for the call and closed again): the skills open such doors
    on their way, and the bot then heads for its goal instead of exploring door by door. The
    doors a remaining part of the mission asks to open stay as they are, so that part is not
    done already. Rooms behind locked doors stay unseen, so it plans key, unlock, then goal, as
    it does when playing.
    """
    env = env.unwrapped
    named = _named_doors(remaining_parts(env.instrs))
    closed = [cell for cell in env.grid.grid if cell is not None and cell.type == "door" and not cell.is_open
              and not cell.is_locked and not any(cell is door for door in named)]
    try:
        with time_limit(time_limit_s):
            for door in closed:
                door.is_open = True
            bot = make_oracle_bot(env)
            bot.replan()
            return choice_from_stack(bot)
    except BotTimeout:
        return None
    except Exception:  # the bot asserts on states it cannot plan from
        return None
    finally:
        for door in closed:
            door.is_open = False


def nearest_useful_door(env) -> int | None:
    """Fallback choice: open/unlock the closest door that is closed (or locked, key at hand)."""
    goals = achievable_goals(env, "open") + achievable_goals(env, "unlock")
    if not goals:
        return None
    ax, ay = env.unwrapped.agent_pos
    best, best_distance = None, None
    for j in range(env.unwrapped.height):
        for i in range(env.unwrapped.width):
            choice = _door_choice(env.unwrapped.grid.get(i, j))
            distance = abs(i - ax) + abs(j - ay)
            if choice in goals and (best_distance is None or distance < best_distance):
                best, best_distance = choice, distance
    return best


def state_key(env) -> int:
    """int64 key of what the oracle sees: the full grid (agent, carried object), the mission and
    its progress (`mission_progress`, nothing for a one-part mission, so those keys are as
    before)."""
    seen = envs.full_grid(env).tobytes() + env.unwrapped.mission.encode() + mission_progress(env)
    digest = hashlib.blake2b(seen, digest_size=8)
    return int(np.frombuffer(digest.digest(), np.int64)[0])


class BotTeacher(ImmediateTeacher):
    """The oracle behind the `teachers.base.Teacher` interface: labels are computed at once, in
    the caller's thread (milliseconds; the bot's guard needs the main thread's SIGALRM).

    ``accuracy`` p < 1 makes a teacher of known quality: with probability p a state's label is
    the oracle's, otherwise a uniformly random goal naming an object or door on the grid (the
    oracle's own included). The draw is a function of (seed, state key) alone, so a run repeats
    whatever order states arrive in, and a state asked twice gets the same label.

    ``label_path``: a label file (`store.LabelStore`) that keeps every label as it is made, so
    a resumed run still knows the labels of the states in its replay (they are looked up by
    key, and a key cannot be turned back into a state to ask again)."""

    name = "bot"

    def __init__(self, time_limit_s: float = BOT_TIME_LIMIT, accuracy: float = 1.0, seed: int = 0,
                 label_path: str | None = None):
        if not 0.0 <= accuracy <= 1.0:
            raise ValueError(f"bot accuracy must be in [0, 1], got {accuracy}")
        self.time_limit_s, self.accuracy, self.seed = time_limit_s, accuracy, seed
        # The seed draws the dial's random labels: the oracle's own do not depend on it.
        identity = f"bot|accuracy={accuracy}" + (f"|seed={seed}" if accuracy < 1 else "")
        super().__init__(identity, label_path, ("random",))

    def _noisy(self, env, key: int, choice: int | None) -> int | None:
        if choice is None or self.accuracy >= 1.0:
            return choice
        rng = np.random.default_rng([self.seed, key & (2**63 - 1)])
        if rng.random() < self.accuracy:
            return choice
        from jaxhrl.teachers.areas import present_choices

        self._counts["random"] += 1
        legal = present_choices(env) or list(range(grammar.NUM_CHOICES))
        return int(rng.choice(legal))

    def state_key(self, env) -> int:
        return state_key(env)

    def choose(self, env, key: int) -> int | None:
        return self._noisy(env, key, bot_choice(env, self.time_limit_s))

    def ask(self, env, timeout: float | None = None) -> int | None:
        choice = bot_choice(env, self.time_limit_s if timeout is None else timeout)
        return self._noisy(env, state_key(env), choice)
