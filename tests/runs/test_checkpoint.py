import chex
import jax
from conftest import TINY_NET, VIEW, copy_state, random_rollout

from jaxhrl.nets.actor_critic import ActorCritic
from jaxhrl.rl import agent, learners
from jaxhrl.runs.checkpoint import Checkpointer

PPO = learners.PPOConfig(num_envs=4, num_steps=8, recurrence=4, minibatches=2, epochs=1)


def test_checkpoint_round_trip_restores_params_optimizer_and_host_state(tmp_path):
    net = ActorCritic(TINY_NET)
    update = learners.make_ppo_update(PPO)
    fresh = agent.init_train_state(net, learners.make_ppo_optimizer(PPO), VIEW, jax.random.key(0))
    state, _ = update(copy_state(fresh), random_rollout(0), jax.random.key(1))
    ckpt = Checkpointer(tmp_path / "checkpoints")
    ckpt.save(1, state, {"frames": 128, "episodes": [1, 2, 3, 4]})
    ckpt.close()

    restored, host = Checkpointer(tmp_path / "checkpoints").restore(copy_state(fresh))
    assert host == {"frames": 128, "episodes": [1, 2, 3, 4]}
    chex.assert_trees_all_equal(restored.params, state.params)
    chex.assert_trees_all_equal(restored.opt_state, state.opt_state)
    assert int(restored.step) == int(state.step)
    # Restoring into the existing state keeps apply_fn/tx: the jitted update does not retrace.
    update(restored, random_rollout(1), jax.random.key(2))
    assert update._cache_size() == 1
