"""The teacher as a Q-prior: the acting Q-values are the DQN's plus the prior's, the TD loss
never moves the prior, the labels never move the DQN, and the prior learns the teacher."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhrl.planner import dqn, prior
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.planner.learner import Learner
from jaxhrl.planner.teaching import bonus_scale, margin_scale, teacher_heard
from tests.planner.test_advice_mechanisms import TINY, _batch


def _fresh(weight=0.5, seed=0):
    net = prior.PriorQNet(TINY, weight)
    return net, dqn.init_dqn_state(net, dqn.DQNConfig(margin_weight=0.0), (6, 6, 6), jax.random.key(seed))


def test_the_acting_q_values_are_the_dqns_plus_weight_times_the_priors_confidence():
    net, state = _fresh(weight=0.7)
    batch = _batch(np.random.default_rng(0))
    inputs = (batch.grid, batch.tokens, batch.mask)
    q = net.apply(state.params, *inputs, method=lambda m, *x: m.q(*x))
    logits = net.apply(state.params, *inputs, method=prior.PriorQNet.prior_logits)
    np.testing.assert_allclose(net.apply(state.params, *inputs), q + 0.7 * jax.nn.sigmoid(logits), rtol=1e-6)


def test_td_moves_only_the_dqn_and_the_labels_only_the_prior():
    net, state = _fresh()
    batch = _batch(np.random.default_rng(1))
    cfg = dqn.DQNConfig(margin_weight=0.0)
    label = np.full(8, 3, np.int32)
    td_only = dqn.make_dqn_update(net, cfg)
    with_prior = dqn.make_dqn_update(net, cfg, prior.prior_term(net))
    before = jax.device_get(state.params)
    after_td, _ = td_only(_fresh()[1], batch, label, np.ones(8, bool), 0.0, False, 0.0)
    after_labels, metrics = with_prior(_fresh()[1], batch, label, np.ones(8, bool), 0.0, False, 0.0)
    changed = lambda a, b: any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))  # noqa: E731
    inner = lambda p, part: p["params"][part]  # noqa: E731
    assert changed(inner(after_td.params, "q"), inner(before, "q"))
    assert not changed(inner(after_td.params, "prior"), inner(before, "prior"))  # the sum's prior gradient is stopped
    assert changed(inner(after_labels.params, "prior"), inner(before, "prior"))
    # Adam's first step depends on the gradient's sign only, so the DQN's step is the same with labels
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-9),
                 inner(after_labels.params, "q"), inner(after_td.params, "q"))
    assert float(metrics["prior_loss"]) > 0


def test_the_prior_loss_counts_valid_labelled_states_only_and_sums_over_valid_choices():
    logits = np.zeros((3, 4), np.float32)
    valid = np.array([[1, 1, 0, 0], [1, 1, 1, 1], [1, 0, 1, 1]], bool)
    label = np.array([0, 2, 1], np.int32)  # the third label is not a valid choice
    has = np.array([True, False, True])
    loss, accuracy = prior.prior_loss(logits, valid, label, has)
    np.testing.assert_allclose(float(loss), 2 * np.log(2), rtol=1e-6)  # one state, two valid choices at p = 0.5
    assert float(accuracy) == 1.0  # a tie goes to the first valid choice, the label


def test_the_prior_runs_on_the_labelled_states_alone_with_the_whole_batchs_loss_and_gradient():
    net, state = _fresh()
    batch = _batch(np.random.default_rng(3), b=16)
    label = np.arange(16, dtype=np.int32) % 7

    def loss(params, has, labelled_only, rows=np.arange(16)):
        logits_of = lambda r: net.apply(params, batch.grid[r], batch.tokens[r], batch.mask[r],  # noqa: E731
                                        method=prior.PriorQNet.prior_logits)
        if labelled_only:
            return prior.labelled_loss(logits_of, batch.valid, label, has)[0]
        return prior.prior_loss(logits_of(rows), batch.valid[rows], label[rows], has[rows])[0]

    few = np.zeros(16, bool)
    few[[2, 9, 13]] = True  # three labels: a quarter of the batch (four rows) holds them
    grad = jax.value_and_grad(loss)
    (whole, g_whole), (alone, g_alone) = grad(state.params, few, False), grad(state.params, few, True)
    np.testing.assert_allclose(float(alone), float(whole), rtol=1e-6)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-7), g_alone, g_whole)
    # More labels than a quarter of the batch: its first ones in batch order
    many = np.ones(16, bool)
    many[[0, 5]] = False
    np.testing.assert_allclose(float(loss(state.params, many, True)),
                               float(loss(state.params, many, False, np.array([1, 2, 3, 4]))), rtol=1e-6)


def test_the_prior_learns_a_teacher_that_names_one_choice_and_the_sum_then_prefers_it():
    net, state = _fresh(weight=1.0)
    batch = _batch(np.random.default_rng(2))
    batch = batch._replace(reward=np.zeros(8, np.float32), discount=np.zeros(8, np.float32))  # returns say nothing
    update = dqn.make_dqn_update(net, dqn.DQNConfig(margin_weight=0.0, lr=3e-3), prior.prior_term(net))
    label = np.full(8, 5, np.int32)
    for _ in range(150):
        state, metrics = update(state, batch, label, np.ones(8, bool), 0.0, False, 0.0)
    assert float(metrics["prior_accuracy"]) == 1.0
    q = np.asarray(net.apply(state.params, batch.grid, batch.tokens, batch.mask))
    assert (q.argmax(-1) == 5).all() and float(metrics["prior_agreement"]) == 1.0


def test_with_the_prior_the_teacher_adds_no_bonus_nor_margin_but_is_still_asked():
    cfg = PlannerTrainConfig(teacher="mission", advice="prior", bonus=0.1)
    assert bonus_scale(cfg, 0) == 0.0 and margin_scale(cfg, 0) == 0.0
    assert teacher_heard(cfg, 10**9)


@pytest.mark.parametrize("advice", ["prior"])
def test_a_checkpoint_round_trip_keeps_the_prior(advice):
    cfg = PlannerTrainConfig(teacher="mission", advice=advice, env="BabyAI-GoToObj-v0", net=TINY)
    learner = Learner(cfg)
    assert set(learner.state.params["params"]) == {"q", "prior"}
    saved = learner.to_save()
    other = Learner(cfg)
    other.restore(saved)
    jax.tree.map(np.testing.assert_array_equal, other.state.params, learner.state.params)


def test_tiebreak_takes_the_priors_choice_within_delta_of_the_best_q_value_else_the_best():
    net = prior.PriorQNet(TINY, 0.0)  # tiebreak: the prior beside the Q-values, not in them
    state = prior.flat_start(dqn.init_dqn_state(net, dqn.DQNConfig(margin_weight=0.0), (6, 6, 6), jax.random.key(2)))
    batch = _batch(np.random.default_rng(3))
    inputs = (batch.grid, batch.tokens, batch.mask)
    teacher = np.asarray(net.apply(state.params, *inputs, method=prior.PriorQNet.prior_logits)).argmax(-1)
    choose = prior.make_tiebreak_values(net, 0.05)
    np.testing.assert_array_equal(np.asarray(net.apply(state.params, *inputs)), 0.0)  # flat start, no prior added
    np.testing.assert_array_equal(np.asarray(choose(state.params, *inputs, batch.valid)).argmax(-1), teacher)

    def with_q(best_value, best=7):  # Q = best_value on choice `best`, 0 elsewhere
        params = jax.device_get(state.params)
        last = max(k for k in params["params"]["q"] if k.startswith("Dense_"))
        bias = np.zeros(48, np.float32)
        bias[best] = best_value
        params["params"]["q"][last]["bias"] = bias
        return np.asarray(choose(params, *inputs, batch.valid)).argmax(-1)

    np.testing.assert_array_equal(with_q(0.03), teacher)  # the teacher's choice is 0.03 below: taken
    np.testing.assert_array_equal(with_q(1.0), 7)  # 1.0 below: the best is taken
    delta = {"now": 0.05}
    choose = prior.make_tiebreak_values(net, lambda: delta["now"])  # annealed: read at each call
    np.testing.assert_array_equal(with_q(0.03), teacher)
    delta["now"] = 0.0  # annealed away: the DQN's own greedy choice, even 0.03 above the teacher's
    np.testing.assert_array_equal(with_q(0.03), 7)


def test_a_relative_delta_is_a_share_of_the_best_q_value_and_only_exact_ties_below_zero():
    q = jnp.array([[1.0, 0.96, 0.9], [0.02, 0.0195, 0.0], [0.0, 0.0, -0.1], [-0.1, -0.1001, -0.2]])
    valid = jnp.ones_like(q, bool)
    logits = jnp.array([[0.0, 1.0, 0.0]] * 4)  # the prior names choice 1 in every state
    absolute = np.asarray(prior.teacher_near_best(q, logits, valid, 0.05)[1])
    relative = np.asarray(prior.teacher_near_best(q, logits, valid, 0.05, relative=True)[1])
    np.testing.assert_array_equal(absolute, [True, True, True, True])
    # 0.96 >= 0.95 * 1; 0.0195 >= 0.95 * 0.02 = 0.019; an exact tie at 0; below 0 nothing passes but a tie
    np.testing.assert_array_equal(relative, [True, True, True, False])
    np.testing.assert_array_equal(np.asarray(prior.teacher_near_best(q * 10, logits, valid, 0.05, relative=True)[1]),
                                  relative)  # the same rule whatever the scale of the rewards


def test_a_relative_tiebreak_leaves_the_ties_of_a_state_rated_near_zero_to_the_q_values():
    from jaxhrl.planner.budget import EpisodeBudget

    net = prior.PriorQNet(TINY, 0.0)
    state = prior.flat_start(dqn.init_dqn_state(net, dqn.DQNConfig(margin_weight=0.0), (6, 6, 6), jax.random.key(2)))
    batch = _batch(np.random.default_rng(3))
    inputs = (batch.grid, batch.tokens, batch.mask)
    teacher = np.asarray(net.apply(state.params, *inputs, method=prior.PriorQNet.prior_logits)).argmax(-1)
    assert not (teacher == 7).any()

    def with_q(best_value, relative, best=7):
        params = jax.device_get(state.params)
        last = max(k for k in params["params"]["q"] if k.startswith("Dense_"))
        bias = np.zeros(48, np.float32)
        bias[best] = best_value
        params["params"]["q"][last]["bias"] = bias
        choose = prior.make_tiebreak_values(net, 0.05, relative)
        return np.asarray(choose(params, *inputs, batch.valid)).argmax(-1)

    np.testing.assert_array_equal(with_q(0.03, relative=False), teacher)  # 0.03 below: a tie by 0.05
    np.testing.assert_array_equal(with_q(0.03, relative=True), 7)  # but all of the best's value: no tie
    np.testing.assert_array_equal(with_q(0.0, relative=True), teacher)  # an exact tie is the teacher's
    learner = Learner(PlannerTrainConfig(teacher="mission", tiebreak_relative=True, tiebreak_budget=1e9,
                                         env="BabyAI-GoToObj-v0", net=TINY))
    assert isinstance(learner.q_values, EpisodeBudget) and learner.q_values.relative


def test_an_annealed_tiebreak_stops_asking_the_teacher_when_its_delta_reaches_zero():
    from jaxhrl.planner.teaching import teacher_heard, tiebreak_delta

    cfg = PlannerTrainConfig(teacher="mission", advice="tiebreak", filter_delta=0.04, bonus_anneal_frames=1000)
    assert tiebreak_delta(cfg, 0) == pytest.approx(0.04) and tiebreak_delta(cfg, 750) == pytest.approx(0.01)
    assert teacher_heard(cfg, 999) and not teacher_heard(cfg, 1000) and tiebreak_delta(cfg, 5000) == 0.0
    always = PlannerTrainConfig(teacher="mission", advice="tiebreak")
    assert tiebreak_delta(always, 10**6) == always.filter_delta and teacher_heard(always, 10**6)


def test_tiebreak_select_plays_the_tiebreak_rule_the_same_q_values_greedy_choice_or_the_priors():
    learner = Learner(PlannerTrainConfig(teacher="mission", advice="tiebreak-select", env="BabyAI-GoToObj-v0",
                                         net=TINY))
    (rule, params), (greedy, same), (imitation, also) = learner.heads()  # the third: --select-imitation's
    assert params is same is also  # one network: the heads differ in how they read it
    batch = _batch(np.random.default_rng(4), size=(8, 8))
    inputs = (batch.grid, batch.tokens, batch.mask, batch.valid)
    q = np.asarray(learner.net.apply(params, *inputs[:3]))
    teacher = np.asarray(learner.net.apply(params, *inputs[:3], method=prior.PriorQNet.prior_logits)).argmax(-1)
    np.testing.assert_array_equal(np.asarray(greedy(params, *inputs)).argmax(-1), q.argmax(-1))
    np.testing.assert_array_equal(np.asarray(rule(params, *inputs)).argmax(-1), teacher)  # flat start: all tie
    np.testing.assert_array_equal(np.asarray(imitation(params, *inputs)).argmax(-1), teacher)


@pytest.mark.parametrize("delta", [0.0, 0.05, 100.0])
def test_the_heads_choices_in_one_pass_are_each_heads_own(delta):
    learner = Learner(PlannerTrainConfig(teacher="mission", env="BabyAI-GoToObj-v0", net=TINY))
    leaves, tree = jax.tree.flatten(learner.state.params)  # off the flat start, so that the heads differ
    keys = jax.random.split(jax.random.key(5), len(leaves))
    params = jax.tree.unflatten(tree, [x + 0.3 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)])
    learner.delta = delta
    batch = _batch(np.random.default_rng(6), size=(16, 8))
    inputs = (batch.grid, batch.tokens, batch.mask, batch.valid)
    together = np.asarray(learner.head_choices(params, *inputs))
    apart = [np.asarray(values(params, *inputs)).argmax(-1) for values, _ in learner.heads()]
    np.testing.assert_array_equal(together, np.stack(apart))
    assert (together[1] != together[2]).any()  # the Q-values and the prior disagree somewhere
    if delta in (0.0, 100.0):  # the tiebreak rule: the greedy choice at 0, the prior's everywhere at 100
        np.testing.assert_array_equal(together[0], together[1 if delta == 0 else 2])


def test_the_labels_leave_the_q_values_steps_unchanged_when_each_network_is_clipped_on_its_own():
    net = prior.PriorQNet(TINY, 0.0)
    batch = _batch(np.random.default_rng(5))
    label = np.arange(8, dtype=np.int32)

    def q_after(cfg, labelled):  # the Q-network's parameters after three steps on one batch
        state = dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(0))
        update = dqn.make_dqn_update(net, cfg, prior.prior_term(net, 0.05))
        for _ in range(3):
            state, metrics = update(state, batch, label, np.full(8, labelled), 0.0, False, 0.0)
        return jax.device_get(state.params["params"]["q"]), float(metrics["grad_norm"])

    for clip_each in (True, False):
        cfg = dqn.DQNConfig(margin_weight=0.0, max_grad_norm=0.5, clip_each_network=clip_each)
        (taught, norm), (untaught, _) = q_after(cfg, True), q_after(cfg, False)
        assert norm > cfg.max_grad_norm  # the prior's loss alone is over the clip
        same = all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(taught), jax.tree.leaves(untaught)))
        assert same == clip_each  # one norm over both: the labels shrink the Q-values' steps
