"""Trust learned from outcomes: which of two (or three) Q functions acts, chosen by what each earns.

With ``--advice select`` two networks learn from the same replay: the taught one (the teacher's
bonus and margin loss, as with ``direct``) and a critic that never hears the teacher (`qfilter`'s,
without its filter). With ``--advice prior-select`` the two are one network's two readings
(`prior`): the prior's own choice (the teacher as learnt) and the sum that learns around it.
With ``--advice tiebreak-select`` they are two rules over one network (`prior`'s tiebreak): the
tiebreak rule and the Q-values' own greedy choice, which learn from both heads' episodes alike,
and an episode scores its return rather than its success (a teacher's detours cost time before
they cost successes). Each episode is played by one of them, picked at the episode's start: with
probability ``2 * min_share`` uniformly, else the one whose last ``window`` episodes scored
more on average (the taught one on a tie, or while either has fewer than ``min_episodes``). So a right
teacher keeps acting as long as it pays, a wrong one is outplayed once the critic's own returns
pass it, and each network plays at least ``min_share`` of the episodes, which keeps the critic's
data its own in part. Evaluation uses the better of the two by the same windows.

With ``aligned`` (tiebreak-select) the two are compared over the same stretch of training: the
scores of each head's episodes among the last ``window / min_share`` episodes of either, not
each head's own last ``window``. Otherwise the head that plays less is judged by older
episodes, from when the Q-values were worse (and at the start by the first episodes, which all
go to the taught head), and a head once behind rarely gets back.

With tiebreak-select a third head is judged too (``--select-imitation``, the default): the
prior's own choice, the teacher as the prior has learnt it. By default it plays only its
exploration share of the episodes (``playing``: the heads that may play beyond it), so the
Q-values learn from the two rules' episodes whatever the teacher, and evaluation takes it where
its episodes earned the most: a right teacher as learnt is then the planner, a wrong one is not.
With ``--imitation-plays`` it also plays the episodes its scores win: a right teacher then acts
beyond the Q-values' near ties in training too (a faster start), but a wrong one that earns
more than the Q-values do at first plays most episodes, and the Q-values, learning from them,
stay at its level (the mission teacher, docs/results.md).

With ``probes`` (``--probe-envs``) the first that many envs play greedily, with no epsilon,
each episode by the next head in turn, and evaluation takes the head whose last ``probe_window``
such episodes scored best, once each has ``min_probes``; their scores stay out of the training
comparison. Training episodes are mostly exploration early on (epsilon is 0.81 at 50k frames of
a 1e6-frame run), so their scores barely tell the heads apart where evaluation, which plays
greedily, would: the probes score each head as evaluation plays it.

The selector draws from a generator of its own, so choosing heads does not change the loop's
other random draws; its windows and generator are saved with the run.
"""

from __future__ import annotations

from collections import deque

import numpy as np

HEADS = ("taught", "critic", "imitation")  # the names of the heads, in `Learner.heads` order


class HeadSelector:
    def __init__(self, num_envs: int, seed: int, window: int = 100, min_share: float = 0.2,
                 min_episodes: int = 20, aligned: bool = False, heads: int = 2, playing: int | None = None,
                 probes: int = 0, min_probes: int = 5, probe_window: int = 30):
        self.window, self.min_share, self.min_episodes = window, min_share, min_episodes
        self.probes, self.min_probes = probes, min_probes
        # Fewer than the training windows: two probe envs of 16 play about one episode in eight.
        self.probe_results = [deque(maxlen=probe_window) for _ in range(heads)]
        self.probe_turn = 0  # the head of the next probe episode
        self.playing = heads if playing is None else playing  # the first `playing` heads may play beyond exploring
        self.aligned, self.names = aligned, HEADS[:heads]
        self.rng = np.random.default_rng([seed, 4])
        self.results = [deque(maxlen=window) for _ in self.names]
        self.recent = deque(maxlen=int(window / min_share))  # (head, score) of every head's episodes, aligned
        self.head = np.zeros(num_envs, np.int64)
        self.played = np.zeros(heads, np.int64)  # episodes started per head since the last log
        for i in range(num_envs):
            self._start(i)

    def best(self, among: int | None = None) -> int:
        """The head whose window scored best, of all (evaluation) or of the first ``among``.
        Evaluation (``among`` None) reads the probes' windows where every head has enough."""
        if among is None and self.probes and min(map(len, self.probe_results)) >= self.min_probes:
            return int(np.argmax([np.mean(r) for r in self.probe_results]))
        results = self._windows()[:among]
        if min(len(r) for r in results) < self.min_episodes:
            return 0
        return int(np.argmax([np.mean(r) for r in results]))  # the first of equals: taught first

    def _windows(self) -> list:
        """Each head's scores that the comparison reads."""
        if not self.aligned:
            return self.results
        return [[score for head, score in self.recent if head == h] for h in range(len(self.names))]

    def is_probe(self, i: int) -> bool:
        return i < self.probes

    def _start(self, i: int) -> None:
        if self.is_probe(i):
            self.head[i], self.probe_turn = self.probe_turn, (self.probe_turn + 1) % len(self.names)
            return
        explore = self.rng.random() < 2 * self.min_share
        self.head[i] = self.rng.integers(len(self.names)) if explore else self.best(self.playing)
        self.played[self.head[i]] += 1

    def episode_ended(self, i: int, score: float) -> None:
        """Env ``i`` ended an episode with ``score`` (its success, or its return): count it for its
        head, and pick the head of its next one."""
        if self.is_probe(i):
            self.probe_results[self.head[i]].append(float(score))
            self._start(i)
            return
        self.results[self.head[i]].append(float(score))
        self.recent.append((int(self.head[i]), float(score)))
        self._start(i)

    def pop_stats(self) -> dict:
        out = {f"select/{name}_share": float(self.played[h] / max(1, self.played.sum()))
               for h, name in enumerate(self.names) if h}
        out["select/eval_head"] = float(self.best())
        for name, results in zip(self.names, self._windows()):
            out[f"select/{name}_success"] = float(np.mean(results)) if results else None
        for name, results in zip(self.names, self.probe_results) if self.probes else ():
            out[f"select/{name}_probe"] = float(np.mean(results)) if results else None
        self.played[:] = 0
        return out

    def state(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "results": [list(r) for r in self.results],
                "head": self.head.tolist(), "recent": [list(x) for x in self.recent],
                "probe_results": [list(r) for r in self.probe_results], "probe_turn": self.probe_turn}

    def restore(self, state: dict | None) -> None:
        if not state:
            return
        self.rng.bit_generator.state = state["rng"]
        self.results = [deque(r, maxlen=self.window) for r in state["results"]]
        self.head = np.array(state["head"], np.int64)
        self.recent = deque((tuple(x) for x in state.get("recent", ())), maxlen=self.recent.maxlen)
        saved = state.get("probe_results") or [[] for _ in self.names]
        self.probe_results = [deque(r, maxlen=old.maxlen) for r, old in zip(saved, self.probe_results)]
        self.probe_turn = int(state.get("probe_turn", 0))
