"""The teacher as a Q-prior: advice that cannot change which policy is optimal.

The agreement bonus and the margin loss write the teacher into the Q-values' targets, so a
teacher that is wrong in the same way in every state (the embedded LLM names the mission's object
even when a locked door is in the way) teaches its own mistake, and what it taught outlasts the
teaching. Here the teacher only sets where the Q-values start:

    Q(s, a) = Q_theta(s, a) + w * p(a | s)

``p`` is a second network of the planner's architecture, the prior, trained by cross-entropy to
say whether the teacher would choose ``a`` in ``s`` (one sigmoid per choice, so no softmax over
choices that the grid may not hold). The TD loss (the usual double-DQN target on the
environment's reward alone, no bonus, no margin) trains ``Q_theta`` through the sum, with the
prior's gradient stopped. The sum is what acts and what is evaluated, so evaluation needs no
teacher: the prior has learnt it.

Why it is safe: the TD fixed point of the sum is the environment's optimal Q, whatever ``p`` is,
so ``Q_theta`` learns ``Q* - w p``, i.e. it learns around the prior (Wiewiora et al., 2003:
look-ahead advice, a state-action potential, leaves the optimal policy unchanged; Q-learning
from a potential is Q-learning from an initial Q). Why it helps: before the returns say
anything the greedy choice is the teacher's, as with the margin loss, so a right teacher starts
the planner where the teacher is; a wrong label's inflated value is bootstrapped away as soon as
the option it names is played and pays nothing (an option that fails runs its 64 frames and
discounts by 0.99^64 = 0.53 each time).

The same reason makes a right teacher's lead short: the first TD targets of every choice
bootstrap from the prior at the next state alike, so after a few updates the prior at ``s`` no
longer decides at ``s``. ``--advice tiebreak`` keeps the teacher where the returns cannot tell it
wrong: the Q-values learn by TD alone (weight 0: no sum, the prior beside them) and the acting
choice is the prior's whenever its Q-value is within ``delta`` of the best, else the best
(`make_tiebreak_values`). What the Q-values learn does not depend on the teacher except through
which choices get played, and the policy never gives up more than ``delta`` of its own
estimated value at a decision; a label whose option the returns show to be worse (a failed
option costs about half the state's value) stops being followed, state by state.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig
from jaxhrl.planner.dqn import masked
from jaxhrl.planner.qfilter import zero_outputs


class PriorQNet(nn.Module):
    """``Q_theta + weight * sigmoid(prior logits)`` with the prior's gradient stopped; the same
    call signature as `PlannerNet`, so acting, evaluation and checkpoints treat it as one."""

    cfg: PlannerNetConfig
    weight: float

    def setup(self):
        self.q = PlannerNet(self.cfg)
        self.prior = PlannerNet(self.cfg)

    def __call__(self, grid, tokens, mask):
        if self.weight == 0 and not self.is_initializing():  # tiebreak: the prior does not enter Q
            return self.q(grid, tokens, mask)
        return self.q(grid, tokens, mask) + self.weight * jax.nn.sigmoid(jax.lax.stop_gradient(
            self.prior(grid, tokens, mask)))

    def q_and_prior_logits(self, grid, tokens, mask):
        return self(grid, tokens, mask), self.prior(grid, tokens, mask)

    def prior_logits(self, grid, tokens, mask):
        return self.prior(grid, tokens, mask)


def flat_start(state):
    """``state`` (a `PriorQNet`'s DQN state) with the DQN part's outputs zeroed (`zero_outputs`),
    in its online and target parameters: until the returns say otherwise the acting choice is
    the prior's, i.e. the teacher's as far as the prior has learnt it, not the random
    initialisation's."""
    def zeroed(params):
        return {**params, "params": {**params["params"], "q": zero_outputs(params["params"]["q"])}}

    return state.replace(params=zeroed(state.params), target_params=zeroed(state.target_params))


def prior_loss(logits, valid, label, has_label):
    """(mean binary cross-entropy, accuracy) over the labelled states whose label is a valid
    choice: the label's sigmoid towards 1, every other valid choice's towards 0, summed over the
    choices (so one state weighs as much as one softmax cross-entropy); accuracy: the label has
    the largest logit among the valid choices."""
    lab = jnp.maximum(label, 0)
    usable = (has_label * jnp.take_along_axis(valid, lab[:, None], -1)[:, 0]).astype(logits.dtype)
    target = jax.nn.one_hot(lab, logits.shape[-1], dtype=logits.dtype)
    per_choice = -(target * jax.nn.log_sigmoid(logits) + (1 - target) * jax.nn.log_sigmoid(-logits))
    per_state = (per_choice * valid).sum(-1)
    right = (jnp.argmax(jnp.where(valid, logits, -jnp.inf), -1) == lab).astype(logits.dtype)
    count = jnp.maximum(usable.sum(), 1.0)
    return (usable * per_state).sum() / count, (usable * right).sum() / count


def prior_rows(batch_size: int) -> int:
    """How many of a batch's states the prior runs on in a gradient step: a quarter of it."""
    return max(1, batch_size // 4)


def labelled_loss(logits_of, valid, label, has_label):
    """`prior_loss` over a batch's labelled states, with the prior run on `prior_rows` of them:
    ``logits_of(rows)`` gives its logits of the batch's ``rows``. The teachers here label a tenth
    to a fifth of the sampled states (3 to 6 of 32), and the loss of the others is 0, so a forward
    and backward pass over the whole batch (half of a tiebreak gradient step's time) is spent on
    zeros. The rows: the labelled ones in batch order, then unlabelled ones as padding (loss 0):
    the same loss and gradient as over the whole batch (summed in another order) while a batch
    holds at most that many labels; beyond, its first ones (a uniform sample of its labelled
    states; with the oracle's or the mission's fifth, one step in six to ten, dropping 3-5 % of
    the labelled samples)."""
    rows = jnp.argsort(~has_label, stable=True)[:prior_rows(len(label))]
    return prior_loss(logits_of(rows), valid[rows], label[rows], has_label[rows])


def make_imitation_values(net: PriorQNet):
    """Jitted ``values(params, grid, tokens, mask, valid) -> [B, 48]``: the prior's logits with
    invalid choices masked, so that its argmax is the teacher's choice as the prior has learnt
    it (the head that imitates, for --advice prior-select)."""
    return jax.jit(lambda params, grid, tokens, mask, valid: masked(
        net.apply(params, grid, tokens, mask, method=PriorQNet.prior_logits), valid))


def make_tiebreak_values(net: PriorQNet, delta, relative: bool = False):
    """``values(params, grid, tokens, mask, valid) -> [B, 48]`` (one jitted call) whose argmax is
    the tiebreak choice: the masked Q-values, with the prior's choice raised above the best where
    its own Q-value is within ``delta`` of it (``relative``: within that share of it,
    `allowed_gap`; the values are read for their argmax only).
    ``delta``: a number, or a function of no arguments that gives the current one (annealed,
    `teaching.teacher_scale`); at 0 the choice is the DQN's own greedy one."""

    @jax.jit
    def values_at(params, grid, tokens, mask, valid, delta):
        q, logits = net.apply(params, grid, tokens, mask, method=PriorQNet.q_and_prior_logits)
        return _tiebreak(masked(q, valid), logits, valid, delta, relative)

    return _at_current_delta(values_at, delta)


def _at_current_delta(fn, delta):
    """``fn(params, grid, tokens, mask, valid, delta)`` called with ``delta``'s current value
    (a number, or a function of no arguments that gives it)."""
    current = delta if callable(delta) else (lambda: delta)
    return lambda params, grid, tokens, mask, valid: fn(params, grid, tokens, mask, valid, np.float32(current()))


def _tiebreak(q, logits, valid, delta, relative: bool):
    """The tiebreak rule's values from the masked Q-values and the prior's logits."""
    teacher, near = teacher_near_best(q, logits, valid, delta, relative)
    chosen = near[:, None] & (jnp.arange(q.shape[-1]) == teacher[:, None]) & (delta > 0)
    return jnp.where(chosen, q.max(-1, keepdims=True) + 1.0, q)


def make_head_choices(net: PriorQNet, delta, relative: bool = False):
    """``choices(params, grid, tokens, mask, valid) -> [3, B]``, one jitted call: each state's
    choice by tiebreak-select's three heads (`heads.HEADS`: the tiebreak rule, the Q-values'
    own greedy choice, the prior's own choice), the same as `make_tiebreak_values`',
    `dqn.make_q_values`' and `make_imitation_values`' argmaxes (a state's values do not depend on
    the other rows of its batch, `evaluation.decision_rows`), from one pass of the two networks
    instead of one per head. ``delta`` as for `make_tiebreak_values`."""

    @jax.jit
    def choices_at(params, grid, tokens, mask, valid, delta):
        q, logits = net.apply(params, grid, tokens, mask, method=PriorQNet.q_and_prior_logits)
        q = masked(q, valid)
        return jnp.stack([_tiebreak(q, logits, valid, delta, relative).argmax(-1), q.argmax(-1),
                          masked(logits, valid).argmax(-1)])

    return _at_current_delta(choices_at, delta)


def prior_choice(logits, valid):
    """[B] the teacher's choice as the prior has learnt it: its likeliest valid choice."""
    return jnp.argmax(masked(logits, valid), -1)


def allowed_gap(best, delta, relative: bool):
    """How far below the best Q-value ``best`` a choice may be and still count as a near tie:
    ``delta``, or with ``relative`` that share of the best (nothing where the best is not
    positive: only exact ties). Relative, the rule does not depend on the scale of the
    rewards, and where the DQN expects little (a state it has not yet learnt to get out of, whose
    choices are all near 0) the teacher decides no tie that the DQN's own noise makes: there
    pure DQN's greedy choice, tried and priced down in turn, is what explores. Arithmetic only,
    so that it serves numpy arrays on the host (`budget`) as it does traced ones."""
    return delta * best * (best > 0) if relative else delta


def teacher_near_best(q, logits, valid, delta: float, relative: bool = False):
    """([B] the prior's choice, [B] whether its masked Q-value ``q`` is within `allowed_gap` of the best)."""
    teacher = prior_choice(logits, valid)
    best = q.max(-1)
    return teacher, jnp.take_along_axis(q, teacher[:, None], -1)[:, 0] >= best - allowed_gap(best, delta, relative)


def prior_term(net: PriorQNet, delta: float | None = None, relative: bool = False):
    """The extra loss of `dqn.dqn_update`: ``(params, batch, label, has_label, q) -> (loss, metrics)``;
    metrics: the prior's loss and accuracy on the labelled states, ``prior_agreement``, and with
    ``delta`` (tiebreak) ``prior_near``: the share of the states where the prior's choice is
    within ``delta`` of the best Q-value, i.e. where the teacher still decides (at --filter-delta,
    also while --bonus-anneal-frames shrinks the acting delta), and ``q_best``, ``prior_near_q_best``:
    the mean best Q-value over the states and over those of them; the last three read on the
    batch's first quarter."""

    def logits_of(params, batch, rows):
        return net.apply(params, batch.grid[rows], batch.tokens[rows], batch.mask[rows], method=PriorQNet.prior_logits)

    def term(params, batch, label, has_label, q):
        loss, accuracy = labelled_loss(lambda rows: logits_of(params, batch, rows), batch.valid, label, has_label)
        # How much the teacher still decides: the share of the states whose acting choice (the
        # sum's greedy one) is the prior's own, read on the batch's first quarter (a uniform
        # sample of the replay; the figures are means over a log interval's hundreds of steps).
        rows = jnp.arange(prior_rows(len(label)))
        logits = jax.lax.stop_gradient(logits_of(params, batch, rows))
        batch = batch._replace(valid=batch.valid[rows])
        q = masked(q[rows], batch.valid)
        teacher, near = teacher_near_best(q, logits, batch.valid, 0.0 if delta is None else delta, relative)
        same = jnp.argmax(q, -1) == teacher
        metrics = {"prior_loss": loss, "prior_accuracy": accuracy, "prior_agreement": same.mean()}
        if delta is not None:
            metrics["prior_near"] = near.mean()
            # Where the teacher decides: the best Q-value of those states against the batch's
            # (a teacher deciding the ties of states the DQN rates near 0 is not being priced).
            best = q.max(-1)
            metrics["q_best"] = best.mean()
            metrics["prior_near_q_best"] = (near * best).sum() / jnp.maximum(near.sum(), 1)
        return loss, metrics

    return term
