"""The Q-filter: the teacher's terms only where a critic that never hears the teacher rates its
label among its best choices (after Nair et al., 2018, who filter a demonstration loss this way).

The agreement bonus and the margin loss trust every label. A teacher that is wrong in the same
way in every state (the embedded LLM names the mission's object even when a locked door is in
the way) then teaches its own mistake: the bonus is a reward on (state, choice), which changes
which policy is optimal, and the margin loss ranks the label first whatever the returns say.

Here a second DQN of the planner's architecture, the critic, learns from the same replay batches
with the environment's reward alone (the same double-DQN target, no bonus, no margin). On each
labelled transition the teacher's terms count only if the critic's Q-value of the label is within
``delta`` of its best valid choice:

    pass(s) = Q_critic(s, label) >= max_a Q_critic(s, a) - delta

The critic starts with its output layers at zero (`flat_start`): all its Q-values are equal, so
every label passes and the teacher speeds the start (a randomly initialised critic would veto
most labels at random). Once the returns show that a label leads nowhere, the critic ranks it below another choice
and the teacher stops being heard in such states, while its right labels keep passing. The critic
reads its online parameters before its own step of the same batch, so its judgement never
contains the teacher's terms. The acting and evaluated policy stays the taught network's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxhrl.nets.planner import PlannerNet
from jaxhrl.planner.dqn import Batch, DQNConfig, DQNState, dqn_update, masked


def zero_outputs(inner: dict) -> dict:
    """A `PlannerNet`'s parameters (the dict under "params") with its output layers (the
    per-choice layer and the grounded head's last one) zeroed: every Q-value is 0, and the first
    gradients reach those layers, so learning starts as usual from there."""
    inner = dict(inner)
    last = max(k for k in inner if k.startswith("Dense_"))  # the layer of 48 outputs
    inner[last] = jax.tree.map(jnp.zeros_like, inner[last])
    for name in [k for k in inner if k.startswith("GroundedHead")]:
        inner[name] = {**inner[name], "q": jax.tree.map(jnp.zeros_like, inner[name]["q"])}
    return inner


def flat_start(state: DQNState) -> DQNState:
    """``state`` with `zero_outputs` applied to its online and target parameters."""
    def zeroed(params):
        return {**params, "params": zero_outputs(params["params"])}

    return state.replace(params=zeroed(state.params), target_params=zeroed(state.target_params))


def label_passes(q_critic, valid, label, has_label, delta: float):
    """[B] bool: labelled transitions whose label the critic rates within ``delta`` of its best."""
    q = masked(q_critic, valid)
    gap = jnp.take_along_axis(q, jnp.maximum(label, 0)[:, None], -1)[:, 0] - q.max(-1)
    return has_label & (gap >= -delta)


def make_filtered_update(net: PlannerNet, cfg: DQNConfig, delta: float, gate: bool = True):
    """Jitted ``update(state, critic, batch, label, has_label, lam, literal, margin_scale, oracle)
    -> (state, critic, metrics)``. ``oracle`` [B]: the oracle's choice of each sampled state where
    it is known (an audit, for the logs only), else -1: the metrics count the labels that pass,
    split by whether they are the oracle's. ``gate`` False: the critic learns beside the taught
    network but every label counts (`heads`, which picks the acting network by returns instead)."""
    update = dqn_update(net, cfg)

    def filtered(state: DQNState, critic: DQNState, batch: Batch, label, has_label, lam, literal, margin_scale,
                 oracle):
        has_label = has_label.astype(bool)
        q_critic = net.apply(critic.params, batch.grid, batch.tokens, batch.mask)
        passed = label_passes(q_critic, batch.valid, label, has_label, delta) if gate else has_label
        critic, critic_metrics = update(critic, batch, label, jnp.zeros_like(has_label), 0.0, False, 0.0)
        state, metrics = update(state, batch, label, passed, lam, literal, margin_scale)
        audited = has_label & (oracle >= 0)
        right, wrong = audited & (label == oracle), audited & (label != oracle)
        count = lambda x: x.sum().astype(jnp.float32)  # noqa: E731  (sums: the log divides their means)
        metrics.update({"critic_loss": critic_metrics["loss"], "filter_labelled": count(has_label),
                        "filter_passed": count(passed), "filter_right": count(right),
                        "filter_right_passed": count(right & passed), "filter_wrong": count(wrong),
                        "filter_wrong_passed": count(wrong & passed)})
        return state, critic, metrics

    return jax.jit(filtered, donate_argnums=(0, 1))


def pass_rates(line: dict) -> dict:
    """The filter's pass rates from a log line's mean counts: of all labels, of the oracle's own
    labels and of the others (None where there were none)."""
    def rate(passed, total):
        total = line.get(f"loss/filter_{total}")
        return None if not total else line[f"loss/filter_{passed}"] / total

    return {"filter/pass_rate": rate("passed", "labelled"), "filter/right_pass_rate": rate("right_passed", "right"),
            "filter/wrong_pass_rate": rate("wrong_passed", "wrong")}
