"""The fast bot's search (`env.bot._Search`: each cell queued once, searches kept for a replan)
finds what minigrid's finds: the same actions over whole episodes, and the same oracle choices."""

import numpy as np
import pytest
from minigrid.utils.baby_ai_bot import BabyAIBot

from jaxhrl.env import envs
from jaxhrl.env.bot import FastBabyAIBot
from jaxhrl.teachers.bot import bot_choice

# The planner's three levels, and two whose missions need blockers moved and objects put next to others.
LEVELS = ["BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0", "BabyAI-GoToObjMazeOpen-v0",
          "BabyAI-PutNextLocal-v0", "BabyAI-BossLevel-v0"]


@pytest.mark.parametrize("env_id", LEVELS)
def test_the_fast_bot_plays_minigrids_bots_actions_and_searches_as_many_cells(env_id):
    for seed in range(3):
        fast_env, stock_env = envs.make_env(env_id), envs.make_env(env_id)
        envs.quiet_reset(fast_env, seed), envs.quiet_reset(stock_env, seed)
        fast, stock = FastBabyAIBot(fast_env), BabyAIBot(stock_env)
        done, steps = False, 0
        while not done and steps < 300:
            action = fast.replan()
            assert action == stock.replan()
            assert fast.bfs_step_counter == stock.bfs_step_counter
            _, _, terminated, truncated, _ = fast_env.step(action)
            stock_env.step(action)
            done, steps = terminated or truncated, steps + 1
        assert fast.bfs_counter == stock.bfs_counter > steps  # several searches a step


def test_the_oracle_chooses_the_same_with_its_searches_kept_or_not(monkeypatch):
    rng = np.random.default_rng(0)
    states = []
    for env_id in LEVELS[:3]:
        for seed in range(8):
            env = envs.make_env(env_id)
            envs.quiet_reset(env, seed)
            for _ in range(int(rng.integers(0, 30))):  # random moves, pickups and toggles
                env.step(int(rng.integers(0, 6)))
            states.append(env)
    kept = [bot_choice(env) for env in states]
    monkeypatch.setattr(FastBabyAIBot, "replan", BabyAIBot.replan)  # no `_searches`: every search from nothing
    assert [bot_choice(env) for env in states] == kept
    assert sum(choice is not None for choice in kept) >= len(kept) - 2
