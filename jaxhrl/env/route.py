"""A shortest-route expert for a grammar goal, for skills that see the whole grid.

The BabyAI bot replans from scratch at every step (a breadth-first search over its whole map
and an object search): with the whole grid known that is most of an imitation step's time, and
it explores, which an agent that sees everything need not imitate. This expert is a pure
function of the state (the encoded grid, the agent's pose, what it carries) and the goal, so the
same state always gets the same action:

* It walks the shortest 4-connected route (breadth-first distances from the cells next to the
  goal's objects) through empty cells and doors (a closed door is toggled when faced, a locked one
  only with its key in hand); objects block. Ties go to the cell ahead, then right, then left.
* goto: face an object of the goal's colour and type. pickup: if carrying something else, drop
  it on an empty cell in front (turning to find one) first, then face the object and pick it up.
  open: face the door and toggle it. unlock: fetch the door's key first (a pickup, with a drop if
  needed), then open the door with it. Where colours repeat, unlock heads for the locked door
  and open for one that is not locked (`goal_doors`).
* Objects in the way (UnblockPickup's blocked doors): where no route passes free cells, the route
  may cross balls, boxes and keys; the expert picks up the one in its way (hands emptied first)
  and carries it on. Whatever it drops goes on a cell beside it where it keeps the goal as
  reachable as it was (never back into the doorway it came from).
* No route even through objects (walls, a locked door without its key): no label (-1).

Distances depend only on the grid, the goal and what is carried, so they are computed once per
change of those (``RouteCache``), not per step.
"""

from __future__ import annotations

import collections

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, DIR_TO_VEC, OBJECT_TO_IDX

from jaxhrl.env import grammar, reachability
from jaxhrl.env.grammar import CHOICES, Choice

LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE, DONE = range(7)  # minigrid's Actions
DIRECTIONS = tuple(tuple(int(v) for v in vec) for vec in DIR_TO_VEC)  # headings 0..3: +x, +y, -x, -y
EMPTY, DOOR, KEY = OBJECT_TO_IDX["empty"], OBJECT_TO_IDX["door"], OBJECT_TO_IDX["key"]
WALKABLE = (EMPTY, OBJECT_TO_IDX["floor"], OBJECT_TO_IDX["goal"])
MOVABLE = tuple(OBJECT_TO_IDX[kind] for kind in reachability.MOVABLE)  # what a skill can pick up
DOOR_OPEN, DOOR_CLOSED, DOOR_LOCKED = 0, 1, 2
UNREACHABLE = -1


def passable(grid: np.ndarray, carrying: tuple[int, int] | None) -> np.ndarray:
    """[W, H] bool: cells a route may cross (``grid``: ``grid.encode()``, [W, H, 3])."""
    obj, color, state = grid[..., 0], grid[..., 1], grid[..., 2]
    doors = obj == DOOR
    ok = np.isin(obj, WALKABLE) | (doors & (state != DOOR_LOCKED))
    if carrying is not None and carrying[0] == KEY:
        ok |= doors & (color == carrying[1])
    return ok


def distances(walk: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """[W, H] int: steps from each cell to the nearest cell next to a ``targets`` cell, through
    ``walk`` cells (UNREACHABLE elsewhere); 0 on walkable cells beside a target."""
    w, h = walk.shape
    dist = np.full((w, h), UNREACHABLE, np.int64)
    queue = collections.deque()
    for x, y in np.argwhere(targets):
        for dx, dy in DIRECTIONS:
            nx, ny = x + dx, y + dy
            if 0 <= nx < w and 0 <= ny < h and walk[nx, ny] and dist[nx, ny] == UNREACHABLE:
                dist[nx, ny] = 0
                queue.append((nx, ny))
    while queue:
        x, y = queue.popleft()
        d = dist[x, y] + 1
        for dx, dy in DIRECTIONS:
            nx, ny = x + dx, y + dy
            if 0 <= nx < w and 0 <= ny < h and walk[nx, ny] and dist[nx, ny] == UNREACHABLE:
                dist[nx, ny] = d
                queue.append((nx, ny))
    return dist


def _turn_towards(direction: int, heading: int) -> int:
    """The turn that brings ``heading`` closer to ``direction`` (behind: left)."""
    return RIGHT if direction == (heading + 1) % 4 else LEFT


class RouteCache:
    """Distance maps of one env, kept while its grid stays the same (one per goal, carried object
    and kind of route)."""

    def __init__(self):
        self._grid, self._maps = None, {}

    def get(self, grid: np.ndarray, targets: np.ndarray, carrying, tag, through: bool = False) -> np.ndarray:
        """Distances to ``targets``; ``through``: the route may cross objects (not the targets)."""
        raw = grid.tobytes()
        if raw != self._grid:
            self._grid, self._maps = raw, {}
        key = (tag, carrying, through)
        if key not in self._maps:
            self._maps[key] = route_distances(grid, targets, carrying, through)
        return self._maps[key]


def route_distances(grid: np.ndarray, targets: np.ndarray, carrying, through: bool = False) -> np.ndarray:
    """Distances to ``targets`` through passable cells; ``through``: also across movable objects
    (not the targets themselves)."""
    walk = passable(grid, carrying)
    if through:
        walk = walk | (np.isin(grid[..., 0], MOVABLE) & ~targets)
    return distances(walk, targets)


def approach(grid, pos, heading, targets, carrying, cache: RouteCache | None, tag) -> int:
    """The next action on the shortest route to face a ``targets`` cell (-1: no route); the
    caller handles the target being in front. With no route through free cells, the shortest one
    through objects: the object in the way is picked up (after a safe drop if hands are full)."""
    cache = cache or RouteCache()
    x, y = pos
    dist = cache.get(grid, targets, carrying, tag)
    through = dist[x, y] == UNREACHABLE  # the agent's cell is never a wall or an object
    if through:
        dist = cache.get(grid, targets, carrying, tag, through=True)
    here = dist[x, y]
    w, h = targets.shape
    if here == UNREACHABLE:
        return -1
    order = (heading, (heading + 1) % 4, (heading + 3) % 4, (heading + 2) % 4)  # ahead, right, left, behind
    if here == 0:  # beside a target: turn to face it
        for d in order[1:]:
            nx, ny = x + DIRECTIONS[d][0], y + DIRECTIONS[d][1]
            if 0 <= nx < w and 0 <= ny < h and targets[nx, ny]:
                return _turn_towards(d, heading)
        return -1
    steps = [d for d in order if 0 <= x + DIRECTIONS[d][0] < w and 0 <= y + DIRECTIONS[d][1] < h
             and dist[x + DIRECTIONS[d][0], y + DIRECTIONS[d][1]] == here - 1]
    if not steps:
        return -1
    d = steps[0]
    nx, ny = x + DIRECTIONS[d][0], y + DIRECTIONS[d][1]
    blocker = through and grid[nx, ny, 0] in MOVABLE
    if blocker and carrying is not None:  # hands full before the object in the way: drop first
        drop = _drop_beside(grid, pos, heading, targets)
        return LEFT if drop is None else drop
    if d != heading:
        return _turn_towards(d, heading)
    if blocker:
        return PICKUP
    door_shut = grid[nx, ny, 0] == DOOR and grid[nx, ny, 2] != DOOR_OPEN
    return TOGGLE if door_shut else FORWARD


def _drop_beside(grid: np.ndarray, pos, heading: int, targets: np.ndarray) -> int | None:
    """DROP, or the turn towards an empty cell beside the agent where a dropped object blocks
    nothing on the way to ``targets`` (in front first, then right, left, behind); None if there
    is no such cell. A cell blocks if the drop cuts the free route there is now, or if it is the
    next cell of the route through objects (dropping there would undo the clearing)."""
    x, y = pos
    free = route_distances(grid, targets, None)[x, y] != UNREACHABLE
    through = None if free else route_distances(grid, targets, None, through=True)
    for d in (heading, (heading + 1) % 4, (heading + 3) % 4, (heading + 2) % 4):
        nx, ny = x + DIRECTIONS[d][0], y + DIRECTIONS[d][1]
        if grid[nx, ny, 0] != EMPTY:
            continue
        if free:
            after = grid.copy()
            after[nx, ny] = (MOVABLE[0], 0, 0)
            if route_distances(after, targets, None)[x, y] == UNREACHABLE:
                continue
        elif through[x, y] != UNREACHABLE and through[nx, ny] == through[x, y] - 1:
            continue
        return DROP if d == heading else _turn_towards(d, heading)
    return None


def action(grid: np.ndarray, pos, heading: int, carrying, choice: Choice | int,
           cache: RouteCache | None = None) -> int:
    """The expert's action (-1: none) for the goal ``choice``.

    ``grid``: ``grid.encode()`` [W, H, 3] (no agent in it); ``pos``, ``heading``: the agent's
    cell and direction; ``carrying``: (object id, colour id) of what it holds, or None.
    """
    if isinstance(choice, int):
        choice = CHOICES[choice]
    x, y = int(pos[0]), int(pos[1])
    fx, fy = x + DIRECTIONS[heading][0], y + DIRECTIONS[heading][1]
    front = tuple(grid[fx, fy]) if 0 <= fx < grid.shape[0] and 0 <= fy < grid.shape[1] else None
    color = COLOR_TO_IDX[choice.color]
    if choice.skill == "unlock" and carrying != (KEY, color):
        return _pickup(grid, (x, y), heading, front, carrying, (KEY, color), cache)
    if choice.skill in ("open", "unlock"):
        doors = goal_doors(grid, color, choice.skill)
        if front is not None and doors[fx, fy]:
            return DONE if front[2] == DOOR_OPEN else TOGGLE
        return approach(grid, (x, y), heading, doors, carrying, cache, choice)
    kind = (OBJECT_TO_IDX[choice.type], color)
    if choice.skill == "pickup":
        return _pickup(grid, (x, y), heading, front, carrying, kind, cache)
    if front is not None and front[:2] == kind:
        return DONE
    targets = (grid[..., 0] == kind[0]) & (grid[..., 1] == kind[1])
    return approach(grid, (x, y), heading, targets, carrying, cache, choice)


def goal_doors(grid: np.ndarray, color: int, skill: str) -> np.ndarray:
    """[W, H] bool: the doors "open/unlock the <colour> door" names. Colours repeat among a
    level's doors (GoToImpUnlock often has a closed door of the locked door's colour), and only a
    locked door can be unlocked: unlock means the locked doors of that colour while one is left,
    open the ones that are not locked. With none of the kind left, any door of the colour."""
    doors = (grid[..., 0] == DOOR) & (grid[..., 1] == color)
    locked = doors & (grid[..., 2] == DOOR_LOCKED)
    meant = locked if skill == "unlock" else doors & ~locked
    return meant if meant.any() else doors


def _pickup(grid, pos, heading, front, carrying, kind, cache) -> int:
    if carrying == kind:
        return DONE
    targets = (grid[..., 0] == kind[0]) & (grid[..., 1] == kind[1])
    tag = ("pickup", kind)
    if carrying is not None:  # hands full: drop it beside, where it blocks nothing on the way
        drop = _drop_beside(grid, pos, heading, targets)
        if drop is not None:
            return drop
        step = approach(grid, pos, heading, targets, carrying, cache, tag)  # look further on
        return LEFT if step < 0 else step
    if front is not None and front[:2] == kind:
        return PICKUP
    return approach(grid, pos, heading, targets, carrying, cache, tag)


_STOCK_SKILLS = {"GoToInstr": "goto", "PickupInstr": "pickup", "OpenInstr": "open"}


def goal_of(env) -> int | None:
    """The grammar goal of ``env``'s instruction: a JaxHRL level's own, or a stock BabyAI GoTo /
    Pickup / Open of one fully described object (None: anything else)."""
    instrs = env.unwrapped.instrs
    if hasattr(instrs, "choice"):
        return grammar.index(*instrs.choice)
    skill, desc = _STOCK_SKILLS.get(type(instrs).__name__), getattr(instrs, "desc", None)
    kind = getattr(desc, "type", None)
    try:
        return grammar.index(skill, desc.color, kind) if skill and desc is not None else None
    except KeyError:  # a colour or type left open, or not in the grammar
        return None


def env_action(env, choice, grid: np.ndarray | None = None, cache: RouteCache | None = None) -> int:
    """`action` for a minigrid env's current state (``grid``: its ``grid.encode()`` if known)."""
    u = env.unwrapped
    grid = u.grid.encode() if grid is None else grid
    carrying = None if u.carrying is None else tuple(int(v) for v in u.carrying.encode()[:2])
    return action(grid, u.agent_pos, int(u.agent_dir), carrying, choice, cache)
