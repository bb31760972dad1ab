"""What a planner run learns: the DQN's training state, and beside it the Q-filter's critic
(`qfilter`) and the advisor (`advice`) where the configuration asks for them. One object, so that
the loop applies a frame's gradient steps, saves and restores them all the same way."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from jaxhrl.env import envs
from jaxhrl.nets.planner import PlannerNet
from jaxhrl.planner import advice, dqn, prior, qfilter
from jaxhrl.planner.budget import EpisodeBudget
from jaxhrl.planner.config import PRIOR_ADVICE, TIEBREAK_ADVICE, PlannerTrainConfig


def planner_net(cfg: PlannerTrainConfig):
    """The network whose Q-values act: the DQN's, or with ``--advice prior`` (or prior-select)
    the sum of it and the teacher's prior (`prior.PriorQNet`)."""
    if cfg.advice in PRIOR_ADVICE:  # tiebreak: the prior beside pure DQN's Q-values, not added to them
        return prior.PriorQNet(cfg.net, 0.0 if cfg.advice in TIEBREAK_ADVICE else cfg.prior_weight)
    return PlannerNet(cfg.net)


def grid_shape(env_id: str) -> tuple[int, int, int]:
    env = envs.make_env(env_id)
    return env.width, env.height, envs.FULL_GRID_CHANNELS


def tiebreak_rule(net, cfg: PlannerTrainConfig, delta):
    """--advice tiebreak's choice rule, as a Q function: per decision (`prior.make_tiebreak_values`)
    or, with --tiebreak-budget, per episode (`budget.EpisodeBudget`)."""
    if cfg.tiebreak_budget > 0:
        return EpisodeBudget(net, cfg.tiebreak_budget, delta, cfg.tiebreak_relative)
    return prior.make_tiebreak_values(net, delta, cfg.tiebreak_relative)


class Learner:
    """``state``: the DQN's (its parameters choose); ``critic``: the Q-filter's or the head
    selector's (`heads`), or None;
    ``advisor``: an `Advisor`, or None."""

    def __init__(self, cfg: PlannerTrainConfig):
        self.cfg = cfg
        self.net = planner_net(cfg)
        shape = grid_shape(cfg.env)
        self.state = dqn.init_dqn_state(self.net, cfg.dqn, shape, jax.random.key(cfg.seed))
        if cfg.advice in PRIOR_ADVICE:
            self.state = prior.flat_start(self.state)
            self.imitation_values = prior.make_imitation_values(self.net)
        self.q_values = dqn.make_q_values(self.net)
        if cfg.advice in TIEBREAK_ADVICE:
            self.greedy_values = self.q_values  # tiebreak-select's other head: the Q-values alone
            self.delta = cfg.filter_delta  # the loop anneals it (`teaching.tiebreak_delta`)
            self.q_values = tiebreak_rule(self.net, cfg, lambda: self.delta)
        # tiebreak-select's heads' training choices in one pass (a budget keeps state per episode: not with one)
        self.head_choices = None
        if cfg.advice == "tiebreak-select" and cfg.tiebreak_budget <= 0:
            self.head_choices = prior.make_head_choices(self.net, lambda: self.delta, cfg.tiebreak_relative)
        self.critic = None
        if cfg.advice in ("q-filter", "select"):
            self.critic = qfilter.flat_start(dqn.init_dqn_state(self.net, cfg.dqn, shape, jax.random.key(cfg.seed + 3)))
            self._update = qfilter.make_filtered_update(self.net, cfg.dqn, cfg.filter_delta,
                                                        gate=cfg.advice == "q-filter")
        elif cfg.advice in PRIOR_ADVICE:  # the teacher only through the prior: no margin loss (nor bonus)
            self._update = dqn.make_dqn_update(self.net, dataclasses.replace(cfg.dqn, margin_weight=0.0),
                                               prior.prior_term(self.net, cfg.filter_delta if cfg.advice in TIEBREAK_ADVICE
                                                                else None, cfg.tiebreak_relative))
        else:
            self._update = dqn.make_dqn_update(self.net, cfg.dqn)
        self.advisor = Advisor(cfg, self.net) if cfg.explore_advice > 0 else None

    def heads(self) -> list:
        """(Q function, parameters) of each network that may act, in `heads.HEADS` order: with
        --advice select the taught DQN and the critic; with prior-select the prior's own choice
        (the teacher as the prior has learnt it) and the sum; with tiebreak-select the tiebreak
        rule and the same Q-values' own greedy choice (with --select-imitation, and the prior's own
        choice); else the DQN alone."""
        if self.cfg.advice == "select":
            return [(self.q_values, self.state.params), (self.q_values, self.critic.params)]
        if self.cfg.advice == "prior-select":
            return [(self.imitation_values, self.state.params), (self.q_values, self.state.params)]
        if self.cfg.advice == "tiebreak-select":
            heads = [(self.q_values, self.state.params), (self.greedy_values, self.state.params)]
            if self.cfg.select_imitation:  # the prior's own choice, the third head
                heads.append((self.imitation_values, self.state.params))
            return heads
        return [(self.q_values, self.state.params)]

    def to_save(self):
        """What a checkpoint holds: the DQN's state alone (as runs without extras always saved
        it), or a tuple of it and the extras."""
        extras = tuple(x for x in (None if self.advisor is None else self.advisor.state, self.critic)
                       if x is not None)
        return (self.state, *extras) if extras else self.state

    def restore(self, saved) -> None:
        if not isinstance(saved, (tuple, list)):
            self.state = saved
            return
        self.state, *extras = saved
        if self.advisor is not None:
            self.advisor.state, *extras = extras
        if self.critic is not None:
            self.critic, = extras

    def apply(self, work) -> list[dict]:
        """The gradient steps of ``work`` [(batch, label, has, oracle, lam, margin_scale)], in order
        (runs in the update worker thread)."""
        metrics = []
        literal = self.cfg.literal_bonus
        for batch, label, has, oracle, lam, margin in work:
            if self.critic is None:
                self.state, m = self._update(self.state, batch, label, has, lam, literal, margin)
            else:
                self.state, self.critic, m = self._update(self.state, self.critic, batch, label, has, lam, literal,
                                                          margin, oracle)
            if self.advisor is not None:  # the same batch and labels: the advisor learns what the bonus sees
                m = {**m, **self.advisor.update(batch, label, has)}
            metrics.append(m)
        return metrics


class Advisor:
    """The advisor's training state beside the DQN's (`planner/advice.py`); ``update`` runs in
    the update worker, ``explore`` in the host loop once that worker's updates are done."""

    def __init__(self, cfg: PlannerTrainConfig, net):
        self.share = cfg.explore_advice
        self.state = advice.init_advisor(net, grid_shape(cfg.env), jax.random.key(cfg.seed + 2), cfg.dqn.lr)
        self._update = advice.make_advice_update(net)
        self._logits = dqn.make_q_values(net)  # the same masked forward pass, read as logits

    def update(self, batch, label, has) -> dict:
        self.state, metrics = self._update(self.state, batch, label, has)
        return metrics

    def explore(self, inputs, idx, rng) -> np.ndarray:
        """Choices for the exploring envs ``idx``, drawn from the advisor's softmax over the valid
        ones (``inputs``: `decision_inputs` of every env)."""
        valid = inputs[3]
        logits = np.asarray(self._logits(self.state.params, *inputs), np.float64)[idx]
        p = np.exp(logits - logits.max(-1, keepdims=True)) * valid[idx]
        p /= p.sum(-1, keepdims=True)
        return np.array([rng.choice(len(row), p=row) for row in p], np.int32)
