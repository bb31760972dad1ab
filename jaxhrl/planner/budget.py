"""Tiebreak with a budget per episode: the teacher's choices may give up at most a fixed amount
of the DQN's estimated value over a whole episode, not only at each decision.

Plain tiebreak (`prior.make_tiebreak_values`) takes the prior's choice wherever its Q-value is
within delta of the best. That bounds the cost of one decision, not of an episode: a teacher
whose wrong labels are cheap detours (a goto of some other object costs the frames it takes,
a few hundredths of the state's value, less than delta) is followed at every decision, the
detours add up over the 10-20 decisions of a GoToImpUnlock episode, and the DQN's own data
comes from that detouring policy. The embedded LLM is such a teacher: it names a different
object in different states, none often enough in one state for the returns to price it out.

Here each env carries what is left of the episode's budget (``--tiebreak-budget``, in units
of Q-value, i.e. of return): the prior's choice is taken where its gap below the best Q-value
is at most both delta and what is left, and the gap is then spent. Once spent, the episode
continues on the DQN's own greedy choices. A right teacher's choices cost nothing by the DQN's
estimate wherever the estimate agrees with it (and nothing at all while the Q-values are still
flat at the start), so it keeps deciding; a teacher whose choices the returns rate lower stops
deciding after a few of them, in training and in evaluation alike.

Measured at Figure 4's schedule (docs/results.md): at a budget of 0.05 the embedded LLM's run is
no better than with plain tiebreak although the prior decides a fifth as often, and the oracle
and the dial lose most of their lead; so it is off by default.
"""

from __future__ import annotations

import weakref

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.planner.dqn import masked
from jaxhrl.planner.evaluation import decision_inputs, decision_rows
from jaxhrl.planner.prior import PriorQNet, allowed_gap, make_tiebreak_values, prior_choice


class EpisodeBudget:
    """The tiebreak rule with a budget per episode, for the envs of any `OptionRunner`.

    Called like a Q function it is plain tiebreak (the argmax of its values is the choice for
    states whose episode is not known); `greedy` is the budgeted rule, which `greedy_choices`
    uses. Each runner it sees gets its own budgets (a new evaluation starts full), kept until
    the runner is gone; ``delta`` is a number or a function of no arguments (annealed), a share
    of the best Q-value with ``relative`` (`prior.allowed_gap`)."""

    def __init__(self, net: PriorQNet, budget: float, delta, relative: bool = False):
        self.budget, self.relative = budget, relative
        self.delta = delta if callable(delta) else (lambda: delta)
        self._values = make_tiebreak_values(net, self.delta, relative)
        self._parts = jax.jit(lambda params, grid, tokens, mask, valid: _tiebreak_parts(
            net, params, grid, tokens, mask, valid))
        self._budgets: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self.decisions = self.followed = 0
        self.spent = 0.0

    def __call__(self, params, grid, tokens, mask, valid):
        return self._values(params, grid, tokens, mask, valid)

    def compile(self, params, grid, tokens, mask, valid) -> None:
        """Compile both rules for these inputs' batch size (nothing is spent)."""
        jax.block_until_ready((self(params, grid, tokens, mask, valid), self._parts(params, grid, tokens, mask, valid)))

    def greedy(self, runner, params, idx, mask_absent: bool = True):
        """([n] choices, [n, 48] valid choices) of the envs ``idx``; spends their budgets."""
        n = len(idx)
        rows = decision_rows(idx)
        grid, tokens, mask, valid = decision_inputs(runner, mask_absent, rows)
        best, best_q, teacher, gap = (np.asarray(x)[:n] for x in self._parts(params, grid, tokens, mask, valid))
        left = self._left(runner, idx)
        delta = float(self.delta())
        follow = (gap <= np.minimum(allowed_gap(best_q, delta, self.relative), left)) & (delta > 0)
        spend = np.where(follow, np.maximum(gap, 0.0), 0.0)
        self._budgets[runner][1][idx] = left - spend
        self.decisions += n
        self.followed += int(follow.sum())
        self.spent += float(spend.sum())
        return np.where(follow, teacher, best), valid[:n]

    def _left(self, runner, idx) -> np.ndarray:
        """The budget left to the current episode of each env ``idx`` (full at a new episode)."""
        if runner not in self._budgets:  # (not setdefault: its arrays would be built at every decision)
            self._budgets[runner] = (np.full(runner.vec.num_envs, -1, np.int64), np.zeros(runner.vec.num_envs))
        episode, left = self._budgets[runner]
        new = idx[episode[idx] != runner.vec.episodes[idx]]
        episode[new], left[new] = runner.vec.episodes[new], self.budget
        return left[idx]

    def state(self, runner) -> dict | None:
        """``runner``'s budgets, for a checkpoint (so that a resumed run chooses as the unbroken one)."""
        if runner not in self._budgets:
            return None
        episode, left = self._budgets[runner]
        return {"episode": episode.tolist(), "left": left.tolist()}

    def restore(self, runner, saved: dict | None) -> None:
        if saved:
            self._budgets[runner] = (np.array(saved["episode"], np.int64), np.array(saved["left"], np.float64))

    def pop_stats(self) -> dict:
        """tiebreak/followed: the share of decisions that took the prior's choice; tiebreak/spent:
        the budget they spent per decision, since the last call."""
        out = {"tiebreak/followed": self.followed / max(self.decisions, 1),
               "tiebreak/spent": self.spent / max(self.decisions, 1)}
        self.decisions = self.followed = 0
        self.spent = 0.0
        return out


def _tiebreak_parts(net, params, grid, tokens, mask, valid):
    """([B] the best choice, [B] its Q-value, [B] the prior's choice, [B] how far the latter's
    Q-value is below the best)."""
    q, logits = net.apply(params, grid, tokens, mask, method=PriorQNet.q_and_prior_logits)
    q = masked(q, valid)
    teacher = prior_choice(logits, valid)
    best = q.max(-1)
    return jnp.argmax(q, -1), best, teacher, best - jnp.take_along_axis(q, teacher[:, None], -1)[:, 0]
