"""The BabyAI bot, with its search made linear and its view read in place, and the wall-clock
guard every bot loop runs under (its ``replan`` loops forever on some GoToImpUnlock seeds). Used
by the bot expert, the oracle, the midway levels and the commanded benchmark."""

from __future__ import annotations

import contextlib
import functools
import itertools
import signal

import numpy as np

from minigrid.utils.baby_ai_bot import BabyAIBot

from jaxhrl.env.fast_obs import view_offsets


class BotTimeout(BaseException):  # not Exception: the bot must not swallow it
    pass


# Callbacks the interpreter runs between any two bytecodes and whose exceptions it swallows
# (JAX frees device buffers from a gc callback).
SWALLOWING_CALLBACKS = frozenset({"_xla_gc_callback"})


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise BotTimeout if the body runs longer than ``seconds`` (SIGALRM: main thread only)."""

    def handler(signum, frame):
        # Re-armed before raising: if the exception lands somewhere that swallows it (a GC or
        # __del__ callback prints "Exception ignored" and carries on), it fires again shortly.
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        if frame is not None and frame.f_code.co_name in SWALLOWING_CALLBACKS:
            return  # raising there would only print a traceback; the re-armed alarm lands next
        raise BotTimeout

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


class FastBabyAIBot(BabyAIBot):
    """minigrid's BabyAIBot with its breadth-first search's queue popped by index instead of
    ``queue = queue[1:]`` (a copy per pop: quadratic, half of the bot's time on 22x22 grids).
    Same visiting order, same paths, same actions (tested against the original).

    ``doors_passable``: closed, unlocked doors do not stop the search (the bot then walks up to
    them and opens them on its way). For a bot told the whole region at once: the stock search
    stops at closed doors, so it asserts on a goal it knows of behind one."""

    doors_passable = False

    def _process_obs(self):
        """Mark the cells the agent sees as explored. minigrid's version rebuilds, rotates and
        re-encodes the whole view (`gen_obs_grid`) to get its visibility mask, half of a bot step;
        this one reads the view's cells in place and runs the same visibility pass on them
        (bit-identical, tested)."""
        env = self.mission.unwrapped
        view = env.agent_view_size
        offsets = _view_offsets(view)[env.agent_dir]
        xs, ys = env.agent_pos[0] + offsets[0], env.agent_pos[1] + offsets[1]
        inside = (xs >= 0) & (xs < env.width) & (ys >= 0) & (ys < env.height)
        if env.see_through_walls:
            seen = inside
        else:
            # Outside the grid, the view holds walls; the agent's own cell holds what it carries.
            transparent = [[False] * view for _ in range(view)]
            for u, v in zip(*np.nonzero(inside)):
                cell = env.grid.get(int(xs[u, v]), int(ys[u, v]))
                transparent[u][v] = cell is None or cell.see_behind()
            transparent[view // 2][view - 1] = True
            seen = _visible(transparent) & inside
        self.vis_mask[xs[seen], ys[seen]] = True

    def replan(self, action_taken=None):
        self._searches = {}  # the grid holds still until the env steps, after this call
        return super().replan(action_taken)

    def _breadth_first_search(self, initial_states, accept_fn, ignore_blockers):
        """minigrid's search, the same cells tried in the same order with the same parents
        (`_Search`), each search kept until the next `replan`: a replan runs several with the
        same start and other goals (six on a GoToImpUnlock decision, of two or three starts), and
        the cells a search visits do not depend on its goal."""
        self.bfs_counter += 1
        key = (tuple(tuple(state) for state in initial_states), ignore_blockers, self.vis_mask.tobytes())
        searches = getattr(self, "_searches", None)
        search = None if searches is None else searches.get(key)
        if search is None:
            search = _Search(self.mission.unwrapped.grid, self.vis_mask, key[0], ignore_blockers, self.doors_passable)
            if searches is not None:
                searches[key] = search
        path, finish, previous_pos = search.find(accept_fn)
        self.bfs_step_counter += len(previous_pos)
        return path, finish, previous_pos


class _Search:
    """One breadth-first search of minigrid's bot, run only as far as its queries need and resumed
    by the next: the order in which it reaches cells depends on the start, the grid and the seen
    cells, not on the goal (`accept_fn` only decides where it stops), so a query tries the cells
    already reached in their order, then goes on. States are (x, y, heading); the cells a heading
    leads to without turning are queued first, as in minigrid. A cell is queued only the first
    time it is reached (minigrid queues it from every neighbour and skips the later copies when
    they come out; in a FIFO queue the first copy comes out first), and a reached cell's
    neighbours are queued only when the queue runs dry, which keeps minigrid's order: they go to
    its tail either way."""

    def __init__(self, grid, vis_mask, initial_states, ignore_blockers: bool, doors_passable: bool):
        self.grid, self.cells, self.seen = grid, grid.grid, vis_mask.tolist()
        self.ignore_blockers, self.doors_passable = ignore_blockers, doors_passable
        self.queue, self.queued, self.head = [], set(), 0
        self.reached, self.parents, self.expanded = [], {}, 0  # reached: (cell, its heading, its contents)
        self._queue(initial_states, None)

    def find(self, accept_fn):
        """minigrid's (path from the found cell back to the start, found cell, parents of the
        cells tried), or (None, None, parents of every cell reached) if none is accepted."""
        k = 0
        while k < len(self.reached) or self._reach_next():
            pos, _, cell = self.reached[k]
            if accept_fn(pos, cell):
                path = []
                while pos:
                    path.append(pos)
                    pos = self.parents[pos]
                return path, self.reached[k][0], dict(itertools.islice(self.parents.items(), k + 1))
            k += 1
        return None, None, dict(self.parents)

    def _queue(self, states, parent) -> None:
        """Queue the (x, y, heading) ``states`` whose cells were never queued, reached from ``parent``."""
        queued, queue = self.queued, self.queue
        for state in states:
            if (state[0], state[1]) not in queued:
                queued.add((state[0], state[1]))
                queue.append((state, parent))

    def _reach_next(self) -> bool:
        while self.head == len(self.queue):
            if self.expanded == len(self.reached):
                return False
            self._expand(*self.reached[self.expanded])
            self.expanded += 1
        (i, j, di, dj), parent = self.queue[self.head]
        self.head += 1
        inside = 0 <= i < self.grid.width and 0 <= j < self.grid.height
        cell = self.cells[j * self.grid.width + i] if inside else self.grid.get(i, j)  # get raises, as minigrid's
        self.parents[(i, j)] = parent
        self.reached.append(((i, j), (di, dj), cell))
        return True

    def _expand(self, pos, heading, cell) -> None:
        (i, j), (di, dj) = pos, heading
        if not self.seen[i][j]:  # not observed: not expanded
            return
        if cell:
            if cell.type == "wall" or (cell.type == "door" and not cell.is_open
                                       and (cell.is_locked or not self.doors_passable)):
                return
            if cell.type != "door" and not self.ignore_blockers:
                return
        self._queue([(i + k, j + l, k, l) for k, l in ((di, dj), (dj, di), (-dj, -di), (-di, -dj))],  # straight first
                    pos)


@functools.lru_cache(maxsize=None)
def _view_offsets(view: int) -> np.ndarray:
    offsets = view_offsets(view)
    offsets.flags.writeable = False
    return offsets


def _visible(transparent: list[list[bool]]) -> np.ndarray:
    """minigrid's `Grid.process_vis` over one view's transparency, indexed [i][j] (the agent at
    (V // 2, V - 1)): plain Python lists, which beat numpy on a single 11x11 view."""
    w, h = len(transparent), len(transparent[0])
    mask = [[False] * h for _ in range(w)]
    mask[w // 2][h - 1] = True
    for j in range(h - 1, -1, -1):
        for i in range(0, w - 1):
            if mask[i][j] and transparent[i][j]:
                mask[i + 1][j] = True
                if j > 0:
                    mask[i + 1][j - 1] = mask[i][j - 1] = True
        for i in range(w - 1, 0, -1):
            if mask[i][j] and transparent[i][j]:
                mask[i - 1][j] = True
                if j > 0:
                    mask[i - 1][j - 1] = mask[i][j - 1] = True
    return np.array(mask)
