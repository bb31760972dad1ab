"""BabyAI levels whose missions are exactly the goal grammar and whose success is its verifier.

Stock levels word missions differently ("open the door", "pick up a ...") and never name the
goals the planner will command. `GrammarLevel` builds a RoomGrid of ``rows x cols`` rooms with
distractors, closed (and optionally locked) doors, and one goal of one skill:

* goto / pickup: a ball, box or key of a colour no distractor shares, in the agent's room (or, with
  ``open_doors``, in any room: every door is then open, as after the planner opened them);
* open: a closed door of the agent's room (with ``open_doors``: of any room), the only door of
  its colour;
* unlock: likewise a locked door, with its key in a room the agent reaches without passing it;
* with ``far``: the goal (object or door) is in any room the agent reaches without passing a
  locked door, and every door stays closed, so the skill opens doors on its way: what the planner
  commands inside GoToImpUnlock (`reachability.achievable_goals`);
* with ``strict`` (pickup only, BabyAI's own ``PickupInstr(strict=True)``): picking up any other
  object ends the episode as a failure, so a wrong pickup costs at once, not by the time limit.

Levels are registered as
``JaxHRL-{Skill}-{rows}x{cols}-N{distractors}[-L{locked}][-Open|-Far][-S{room}][-T{max_steps}][-Strict]-v0``.

`ImpUnlockSkillLevel` (``JaxHRL-{Skill}-ImpUnlock-T128-v0``) is the test level itself,
BabyAI-GoToImpUnlock's layout, with a random achievable goal of the skill as its mission: exactly
what `benchmarks/skills.py` commands there, from the level's first state.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
from minigrid.core.constants import COLOR_NAMES
from minigrid.envs.babyai.core.roomgrid_level import RejectSampling, RoomGridLevel
from minigrid.envs.babyai.core.verifier import ActionInstr
from minigrid.envs.babyai.goto import GoToImpUnlock

from jaxhrl.env import grammar, verifiers
from jaxhrl.env.reachability import achievable_goals


@dataclasses.dataclass(frozen=True)
class LevelSpec:
    skill: str
    rows: int = 1
    cols: int = 1
    distractors: int = 0
    locked: int = 0
    """Extra locked doors elsewhere (never needed for the goal)."""
    open_doors: bool = False
    """All doors but the goal's (and locked ones) open: the goal may be in any room."""
    far: bool = False
    """The goal in any room reachable without passing a locked door, all doors closed."""
    room_size: int = 8
    max_steps: int = 0
    """Episode time limit, or 0: BabyAI's (4 x room_size^2 x rooms: 576 on 3x3 grids). The far
    levels use 128, the commanded benchmark's budget: a 576-step limit spends most frames on
    failed wandering."""
    strict: bool = False
    """Pickup only: picking up another object fails the episode (BabyAI's strict pickup); on
    non-strict levels a wrong pickup only costs time until the episode ends."""

    def __post_init__(self):
        if self.far and self.open_doors:
            raise ValueError("far and open_doors exclude each other")
        if self.strict and self.skill != "pickup":
            raise ValueError("strict is for pickup levels")

    @property
    def env_id(self) -> str:
        name = f"JaxHRL-{self.skill.capitalize()}-{self.rows}x{self.cols}-N{self.distractors}"
        name += f"-L{self.locked}" if self.locked else ""
        name += "-Open" if self.open_doors else ""
        name += "-Far" if self.far else ""
        name += "" if self.room_size == 8 else f"-S{self.room_size}"
        name += f"-T{self.max_steps}" if self.max_steps else ""
        return name + ("-Strict" if self.strict else "") + "-v0"


class GrammarInstr(ActionInstr):
    """A BabyAI instruction for one grammar choice: success exactly when its verifier holds."""

    def __init__(self, choice: grammar.Choice, strict: bool = False):
        super().__init__()
        self.choice, self.strict = choice, strict

    def surface(self, env):
        return self.choice.text

    def verify_action(self, action):
        if verifiers.achieved(self.env, self.choice):
            return "success"
        if self.strict and action == self.env.actions.pickup and self.env.carrying is not None:
            return "failure"  # carrying something that is not the goal
        return "continue"


class GrammarLevel(RoomGridLevel):
    def __init__(self, spec: LevelSpec, **kwargs):
        self.level = spec
        super().__init__(num_rows=spec.rows, num_cols=spec.cols, room_size=spec.room_size,
                         max_steps=spec.max_steps or None, **kwargs)

    def gen_mission(self):
        spec = self.level
        self.carrying = None  # reset() clears it only after generation; reachability reads it
        i, j = self._rand_int(0, spec.cols), self._rand_int(0, spec.rows)
        self.place_agent(i, j)
        doors = self.connect_all() if spec.rows * spec.cols > 1 else []
        room = self.get_room(i, j)
        locked = self._lock_others(doors, None, spec.locked) if spec.far else []  # first: they bound the goal
        rooms = self._rooms_reachable_without(room, locked) if spec.far else [(i, j)]
        if spec.skill in ("goto", "pickup"):
            if spec.open_doors:
                ti, tj = self._rand_int(0, spec.cols), self._rand_int(0, spec.rows)
            else:
                ti, tj = self._rand_elem(rooms) if spec.far else (i, j)
            target, _ = self.add_object(ti, tj, self._rand_elem(grammar.TYPES), self._rand_color())
            choice = grammar.Choice(spec.skill, target.color, target.type)
        else:
            if spec.open_doors:
                candidates = doors
            else:
                candidates = [d for r in rooms for d in self.get_room(*r).doors
                              if d is not None and not d.is_locked]
            if not candidates:
                raise RejectSampling("no door for the goal")
            target = self._rand_elem(candidates)
            for door in doors:  # make the target's colour unique among doors
                if door is not target and door.color == target.color:
                    door.color = self._rand_elem([c for c in COLOR_NAMES if c != target.color])
            if spec.skill == "unlock":
                target.is_locked, target.is_open = True, False
                ki, kj = self._rand_elem(self._rooms_reachable_without(room, [target, *locked]))
                self.add_object(ki, kj, "key", target.color)  # never behind the door it opens
            choice = grammar.Choice(spec.skill, target.color, "door")
        if not spec.far:
            self._lock_others(doors, target, spec.locked)
        self._add_distractors(spec.distractors, avoid=(choice.color, choice.type))
        if spec.open_doors:  # as after the planner opened them: all but the goal and locked doors
            for door in doors:
                if door is not target and not door.is_locked:
                    door.is_open = True
        self.check_objs_reachable()  # lets paths pass locked doors and blocking objects, hence:
        if spec.far and grammar.index(*choice) not in achievable_goals(self, spec.skill):
            raise RejectSampling("the goal is reachable only past a locked door or an object")
        self.instrs = GrammarInstr(choice, spec.strict)

    def _rooms_reachable_without(self, start, blocked_doors):
        """(col, row) of rooms reachable from ``start`` through doors other than ``blocked_doors``."""
        seen, stack = [], [start]
        while stack:
            room = stack.pop()
            if room in seen:
                continue
            seen.append(room)
            for door, neighbour in zip(room.doors, room.neighbors):
                if door is not None and neighbour is not None and not any(door is b for b in blocked_doors):
                    stack.append(neighbour)
        size = self.room_size - 1
        return [(r.top[0] // size, r.top[1] // size) for r in seen]

    def _add_distractors(self, count, avoid):
        """Random objects in random rooms; none shares the goal's (colour, type), so "the" is exact."""
        combos = [(c, t) for c in COLOR_NAMES for t in grammar.TYPES if (c, t) != avoid]
        for _ in range(count):
            color, kind = self._rand_elem(combos)
            self.add_object(self._rand_int(0, self.level.cols), self._rand_int(0, self.level.rows), kind, color)

    def _lock_others(self, doors, target, count):
        """Locks ``count`` doors other than ``target`` (None: any) and of another colour; returns them."""
        others = [d for d in doors if target is None or (d is not target and d.color != target.color)]
        for door in others[:count]:  # connect_all's order is already random
            door.is_locked, door.is_open = True, False
        return others[:count]


class ImpUnlockSkillLevel(GoToImpUnlock):
    """GoToImpUnlock's grid (3x3 rooms, closed doors, one locked room and its key elsewhere, two
    distractors a room) whose mission is a random goal of ``skill`` achievable from the start."""

    def __init__(self, skill: str, max_steps: int = 128, **kwargs):
        self.skill = skill
        super().__init__(max_steps=max_steps, **kwargs)

    def gen_mission(self):
        self.carrying = None  # as GrammarLevel: reachability reads it before reset() clears it
        super().gen_mission()
        goals = achievable_goals(self, self.skill)
        if not goals:
            raise RejectSampling(f"no achievable {self.skill} goal")
        self.instrs = GrammarInstr(grammar.CHOICES[self._rand_elem(goals)])


def impunlock_env_id(skill: str) -> str:
    return f"JaxHRL-{skill.capitalize()}-ImpUnlock-T128-v0"


def register(spec: LevelSpec) -> str:
    return _register(spec.env_id, GrammarLevel, spec=spec)


def _register(env_id: str, entry_point, **kwargs) -> str:
    if env_id not in gym.registry:  # idempotent: gym warns on a second registration
        gym.register(id=env_id, entry_point=entry_point, kwargs=kwargs)
    return env_id


# Scenes of rising difficulty per skill (the curriculum walks them in order): one room, then more
# distractors, then 2 and 3x3-room grids like the test levels with closed and locked doors around,
# last the goal anywhere behind closed doors (as the planner commands it).
SCENES: dict[str, list[list[LevelSpec]]] = {
    "goto": [
        [LevelSpec("goto", distractors=n) for n in (0, 1, 3, 5, 7)],
        [LevelSpec("goto", 1, 2, distractors=n) for n in (2, 5, 8)],
        [LevelSpec("goto", 3, 3, distractors=n, locked=1) for n in (4, 9, 18)],
        [LevelSpec("goto", 3, 3, distractors=n, open_doors=True) for n in (4, 9, 18)],
        [LevelSpec("goto", 2, 2, distractors=5, far=True, max_steps=128)]  # one or two closed doors away
        + [LevelSpec("goto", 3, 3, distractors=n, locked=1, far=True, max_steps=128) for n in (4, 9, 18)],
    ],
    "pickup": [
        [LevelSpec("pickup", distractors=n) for n in (0, 1, 3, 5, 7)],
        [LevelSpec("pickup", 1, 2, distractors=n) for n in (2, 5, 8)],
        [LevelSpec("pickup", 3, 3, distractors=n, locked=1) for n in (4, 9, 18)],
        [LevelSpec("pickup", 3, 3, distractors=n, open_doors=True) for n in (4, 9, 18)],
        [LevelSpec("pickup", 2, 2, distractors=5, far=True, max_steps=128)]  # one or two closed doors away
        + [LevelSpec("pickup", 3, 3, distractors=n, locked=1, far=True, max_steps=128) for n in (4, 9, 18)],
    ],
    "open": [
        [LevelSpec("open", 1, 2, distractors=n) for n in (0, 2, 5)],
        [LevelSpec("open", 2, 2, distractors=n) for n in (2, 5, 8)],
        [LevelSpec("open", 3, 3, distractors=n, locked=k) for n, k in ((4, 0), (9, 1), (18, 2))],
        [LevelSpec("open", 3, 3, distractors=n, locked=1, open_doors=True) for n in (4, 9, 18)],
        [LevelSpec("open", 2, 2, distractors=5, far=True, max_steps=128)]  # one or two closed doors away
        + [LevelSpec("open", 3, 3, distractors=n, locked=1, far=True, max_steps=128) for n in (4, 9, 18)],
    ],
    "unlock": [
        [LevelSpec("unlock", 1, 2, room_size=s) for s in (5, 6, 8)],  # small rooms first: key, door
        [LevelSpec("unlock", 1, 2, distractors=n) for n in (2, 5)],
        [LevelSpec("unlock", 2, 2, distractors=n) for n in (2, 5, 8)],
        [LevelSpec("unlock", 3, 3, distractors=n, locked=k) for n, k in ((4, 0), (9, 1), (18, 2))],
        [LevelSpec("unlock", 3, 3, distractors=n, locked=1, open_doors=True) for n in (4, 9, 18)],
        [LevelSpec("unlock", 2, 2, distractors=5, far=True, max_steps=128)]  # one or two closed doors away
        + [LevelSpec("unlock", 3, 3, distractors=n, locked=1, far=True, max_steps=128) for n in (4, 9, 18)],
    ],
}

# A strict twin of every pickup level, for fine-tuning (`LevelSpec.strict`): ``...-Strict-v0``.
STRICT_PICKUP = [dataclasses.replace(s, strict=True) for scene in SCENES["pickup"] for s in scene]

# Each skill's far level with BabyAI's small rooms: 3x3 rooms of side 4 (2x2 free cells each, a
# 10x10 grid), for the skills benchmark. Side 3 leaves one free cell a room, where placing the
# goal and its distractors mostly fails BabyAI's rejection sampling.
SMALL_ROOMS = {skill: LevelSpec(skill, 3, 3, distractors=4, locked=1, far=True, room_size=4, max_steps=128)
               for skill in SCENES}

for _spec in ([spec for scenes in SCENES.values() for scene in scenes for spec in scene] + STRICT_PICKUP
              + list(SMALL_ROOMS.values())):
    register(_spec)
for _skill in SCENES:
    _register(impunlock_env_id(_skill), ImpUnlockSkillLevel, skill=_skill)
