"""RolloutCollector: time-limit ends bootstrap from the value of their final observation."""

import jax
import numpy as np
from conftest import VIEW

from jaxhrl.env import envs, vocab
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.actor_critic import ResetLSTM
from jaxhrl.rl import agent
from jaxhrl.rl.rollout import RolloutCollector


def test_time_limit_ends_add_gamma_times_the_final_observations_value(tiny_network):
    n, gamma = 5, 0.9
    vec = VecEnv("BabyAI-GoToObj-v0", n, lambda i, e: envs.train_seed(0, i, e), VIEW)
    for env in vec.envs:  # random actions: most episodes are cut by the time limit
        env.unwrapped.fixed_max_steps, env.unwrapped.max_steps = True, 6
    act, value = agent.make_act(tiny_network), agent.make_value(tiny_network)
    carries, steps = [], []

    def recording_act(*args):
        out = act(*args)
        carries.append(jax.tree.map(np.asarray, out[3]))  # the carry after this step
        return out

    env_step = vec.step

    def recording_step(actions):
        steps.append(env_step(actions))
        return steps[-1]

    vec.step = recording_step
    obs = vec.reset()
    params = tiny_network.init(jax.random.key(0), ResetLSTM.initial_carry(n, 16), obs.image[None], obs.tokens,
                               obs.mask, np.zeros((1, n), np.int32), np.ones((1, n), bool))
    collector = RolloutCollector(vec, recording_act, value, 16, 4, 16, gamma, jax.random.key(1))
    collector.obs = obs
    rollout = collector.collect(params)
    cut = 0
    for t, step in enumerate(steps):
        for i in range(n):
            expected = step.reward[i]
            if step.truncated[i] and not step.terminated[i]:
                tokens, mask = vocab.trim(step.final_obs.tokens[i:i + 1], step.final_obs.mask[i:i + 1])
                carry = tuple(c[i:i + 1] for c in carries[t])
                expected += gamma * float(value(params, carry, step.final_obs.image[i:i + 1], tokens, mask,
                                                np.zeros(1, bool))[0])
                cut += 1
            np.testing.assert_allclose(rollout.reward[t, i], expected, rtol=1e-5, atol=1e-6)
    assert cut >= 5
