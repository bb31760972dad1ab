import time

import jax
import pytest
from conftest import TINY_NET

from jaxhrl.env import envs, grammar
from jaxhrl.nets.actor_critic import ActorCritic
from jaxhrl.rl import agent, learners
from jaxhrl.skills.commanded import BotTimeout, achievable_goals, commanded_success, time_limit


def test_achievable_goals_respect_locked_doors_and_keys():
    env = envs.make_env("BabyAI-UnlockLocal-v0")
    envs.quiet_reset(env, 0)
    doors = [c for c in env.grid.grid if c is not None and c.type == "door"]
    locked = [d for d in doors if d.is_locked]
    assert len(locked) == 1
    color = locked[0].color
    assert achievable_goals(env, "unlock") == [grammar.index("unlock", color, "door")]  # its key is in the room
    assert grammar.index("open", color, "door") not in achievable_goals(env, "open")  # locked: not "open"
    assert grammar.index("pickup", color, "key") in achievable_goals(env, "pickup")
    # Without the key the room behind the locked door stays out of reach.
    for cell in env.grid.grid:
        if cell is not None and cell.type == "key":
            env.grid.grid[env.grid.grid.index(cell)] = None
    assert achievable_goals(env, "unlock") == []


def test_time_limit_interrupts_a_hung_call():
    with pytest.raises(BotTimeout):
        with time_limit(0.05):
            time.sleep(1)


def test_commanded_success_runs_a_policy_on_bot_reached_states():
    net = ActorCritic(TINY_NET)
    state = agent.init_train_state(net, learners.make_ppo_optimizer(learners.PPOConfig()), 7, jax.random.key(0))
    out = commanded_success(agent.make_act(net), state.params, "goto", "BabyAI-GoToImpUnlock-v0", episodes=3,
                            memory=TINY_NET.memory, view=7, max_steps=8)
    assert 0.0 <= out["success_rate"] <= 1.0 and out["bot_failures"] >= 0
