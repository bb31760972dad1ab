"""The BabyAI bot, with its search made linear and its view read in place, and the wall-clock
guard every bot loop runs under (its ``replan`` loops forever on some GoToImpUnlock seeds). Used
by the bot expert, the oracle, the midway levels and the commanded benchmark."""

from __future__ import annotations

import contextlib
import functools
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

    def _breadth_first_search(self, initial_states, accept_fn, ignore_blockers):
        self.bfs_counter += 1
        queue = [(state, None) for state in initial_states]
        grid = self.mission.unwrapped.grid
        previous_pos = dict()
        head = 0
        while head < len(queue):
            state, prev_pos = queue[head]
            head += 1
            i, j, di, dj = state
            if (i, j) in previous_pos:
                continue
            self.bfs_step_counter += 1
            cell = grid.get(i, j)
            previous_pos[(i, j)] = prev_pos
            if accept_fn((i, j), cell):
                path, pos = [], (i, j)
                while pos:
                    path.append(pos)
                    pos = previous_pos[pos]
                return path, (i, j), previous_pos
            if not self.vis_mask[i, j]:  # not observed: not expanded
                continue
            if cell:
                if cell.type == "wall" or (cell.type == "door" and not cell.is_open
                                           and (cell.is_locked or not self.doors_passable)):
                    continue
                if cell.type != "door" and not ignore_blockers:
                    continue
            for k, l in [(di, dj), (dj, di), (-dj, -di), (-di, -dj)]:  # straight ahead first
                queue.append(((i + k, j + l, k, l), (i, j)))
        return None, None, previous_pos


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
