"""Host-side replay of option transitions: a numpy ring buffer and an n-step accumulator."""

from __future__ import annotations

import numpy as np

from jaxhrl.env import grammar, vocab
from jaxhrl.planner.dqn import Batch
from jaxhrl.planner.transitions import OptionEnd


class NStep:
    """Per env, combines n consecutive options into one transition (``n = 1``: unchanged).

    ``R = r_1 + d_1 r_2 + d_1 d_2 r_3 ...`` and ``d = d_1 d_2 ... d_n``; an episode's end flushes
    the env's pending options with shorter horizons. ``extra`` (e.g. the teacher's state key)
    stays with the first option, whose state and choice the transition is about.
    """

    def __init__(self, n: int):
        self.n = n
        self.pending: dict[int, list] = {}

    def add(self, end: OptionEnd, extra=None) -> list[tuple[OptionEnd, object]]:
        queue = self.pending.setdefault(end.env, [])
        queue.append((end, extra))
        out = []
        if end.terminated or end.truncated:
            while queue:
                out.append(self._combine(queue))
                queue.pop(0)
        elif len(queue) == self.n:
            out.append(self._combine(queue))
            queue.pop(0)
        return out

    @staticmethod
    def _combine(queue):
        first, extra = queue[0]
        reward, discount = 0.0, 1.0
        for end, _ in queue:
            reward += discount * end.reward
            discount *= end.discount
        last = queue[-1][0]
        combined = first._replace(reward=reward, discount=discount, next_obs=last.next_obs,
                                  terminated=last.terminated, truncated=last.truncated,
                                  frames=sum(e.frames for e, _ in queue))
        return combined, extra


class ReplayBuffer:
    """Fixed-capacity ring of option transitions for one grid size."""

    def __init__(self, capacity: int, grid_shape, mission_len: int = vocab.MAX_MISSION_LEN):
        self.capacity, self.size, self.cursor = capacity, 0, 0
        self.data = {
            "grid": np.zeros((capacity, *grid_shape), np.uint8),
            "next_grid": np.zeros((capacity, *grid_shape), np.uint8),
            "tokens": np.zeros((capacity, mission_len), np.int32),
            "mask": np.zeros((capacity, mission_len), bool),
            "valid": np.zeros((capacity, grammar.NUM_CHOICES), bool),
            "next_valid": np.zeros((capacity, grammar.NUM_CHOICES), bool),
            "action": np.zeros(capacity, np.int32),
            "reward": np.zeros(capacity, np.float32),
            "discount": np.zeros(capacity, np.float32),
            "key": np.zeros(capacity, np.int64),  # teacher state key of `grid` (0: none)
        }

    def add(self, end: OptionEnd, key: int = 0) -> None:
        d, i = self.data, self.cursor
        d["grid"][i], d["tokens"][i], d["mask"][i], d["valid"][i] = end.obs
        d["next_grid"][i], d["next_valid"][i] = end.next_obs.grid, end.next_obs.valid
        d["action"][i], d["reward"][i] = end.choice, end.reward
        d["discount"][i] = 0.0 if end.terminated else end.discount
        d["key"][i] = key
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int) -> tuple[Batch, np.ndarray]:
        """A uniform batch (mission tokens trimmed to a bucketed length) and its teacher keys."""
        idx = rng.integers(0, self.size, batch_size)
        d = self.data
        length = vocab.bucket_length(int(d["mask"][idx].sum(-1).max(initial=1)))
        batch = Batch(d["grid"][idx], d["tokens"][idx, :length], d["mask"][idx, :length], d["valid"][idx],
                      d["action"][idx], d["reward"][idx], d["discount"][idx], d["next_grid"][idx],
                      d["next_valid"][idx])
        return batch, d["key"][idx]

    def save(self, path) -> None:
        """Write the filled part, compressed (grids are mostly walls); the run scaffold writes it
        under a temporary name and renames it, so a kill never leaves half a file."""
        n = self.size
        np.savez_compressed(path, cursor=self.cursor, **{k: v[:n] for k, v in self.data.items()})

    def load(self, path) -> None:
        """Read a file of `save`; ValueError (the buffer unchanged) if it is damaged or was saved
        for another grid or capacity."""
        try:
            with np.load(path) as f:
                arrays = {k: f[k] for k in self.data}
                cursor = int(f["cursor"])
        except Exception as err:  # noqa: BLE001 - any damage (zip, zlib, npy header, missing key)
            raise ValueError(f"{path} is not a replay file ({type(err).__name__})") from None
        n = len(arrays["action"])
        shapes_ok = all(a.shape == (n, *v.shape[1:]) and a.dtype == v.dtype for a, v in
                        ((arrays[k], v) for k, v in self.data.items()))
        if not shapes_ok or n > self.capacity or not 0 <= cursor < self.capacity or (n < self.capacity and cursor != n):
            raise ValueError(f"{path} does not fit this replay buffer (grid, capacity or cursor)")
        for k, v in self.data.items():
            v[:n] = arrays[k]
        self.size, self.cursor = n, cursor
