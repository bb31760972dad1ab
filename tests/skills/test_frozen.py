"""The frozen skill set: parameters only (no optimiser), one architecture or several."""

import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhrl.benchmarks import skill_act
from jaxhrl.env import grammar
from jaxhrl.nets.actor_critic import ActorCritic, NetworkConfig, ResetLSTM
from jaxhrl.rl import agent, learners
from jaxhrl.runs import config as run_config
from jaxhrl.runs.checkpoint import Checkpointer
from jaxhrl.skills import frozen
from jaxhrl.skills.config import SkillTrainConfig

SMALL = NetworkConfig(conv=(4, 8, 8), memory=16, word_embed=8, goal=16, head=16)
VIEW = 7


def _skill_folder(root: pathlib.Path, skill: str, net: NetworkConfig, seed: int):
    """A skill run folder holding one checkpoint of freshly initialised parameters."""
    cfg = SkillTrainConfig(skill=skill, run_dir=root / skill, env="BabyAI-GoToObj-v0", view=VIEW, net=net)
    state = agent.init_train_state(ActorCritic(net), learners.make_ppo_optimizer(cfg.ppo), VIEW, jax.random.key(seed))
    (root / skill).mkdir(parents=True)
    run_config.save(cfg, root / skill)
    checkpointer = Checkpointer(root / skill / "checkpoints")
    checkpointer.save(1, state, {"frames": 1})
    checkpointer.close()
    return state.params


@pytest.mark.parametrize("mixed", [False, True])
def test_each_env_runs_the_skill_of_its_choice(tmp_path, mixed):
    nets = {s: dataclasses.replace(SMALL, film=mixed and s in ("open", "unlock")) for s in grammar.SKILLS}
    params = {s: _skill_folder(tmp_path, s, nets[s], i) for i, s in enumerate(grammar.SKILLS)}
    skills = frozen.load_skills(tmp_path)
    assert isinstance(skills.params, tuple) and len(skills.params) == len(grammar.SKILLS)
    choices = np.array([grammar.index("goto", "red", "ball"), grammar.index("open", "blue", "door"),
                        grammar.index("pickup", "green", "key"), grammar.index("unlock", "grey", "door")], np.int32)
    image = jax.random.randint(jax.random.key(5), (4, VIEW, VIEW, 3), 0, 3).astype(jnp.uint8)
    reset = np.ones(4, bool)
    action, carry, _ = skills.act(skills.params, skills.initial_carry(4), image, choices, reset, jax.random.key(0),
                                  jnp.asarray(True))
    tokens, mask = frozen._goal_table()
    for env, skill in enumerate(grammar.SKILLS):
        _, logits, _ = ActorCritic(nets[skill]).apply(params[skill], ResetLSTM.initial_carry(4, 16), image[None],
                                                      tokens, mask, choices[None], reset[None])
        assert int(action[env]) == int(jnp.argmax(logits[0, env]))


def test_uneven_groups_keep_each_envs_own_memory_over_two_frames(tmp_path):
    """Groups of 3, 2, 1 and 1 envs (run padded to 4, 2, 1, 1): every env's greedy action and
    LSTM state are its own skill's on the whole batch, also on the second frame, which starts
    from the first frame's state."""
    params = {s: _skill_folder(tmp_path, s, SMALL, i) for i, s in enumerate(grammar.SKILLS)}
    skills = frozen.load_skills(tmp_path)
    wanted = ["goto", "pickup", "goto", "open", "unlock", "pickup", "goto"]
    choices = np.array([grammar.index(s, "red", "door" if s in ("open", "unlock") else "key") for s in wanted],
                       np.int32)
    n, (tokens, mask) = len(wanted), frozen._goal_table()
    carry, expected = skills.initial_carry(n), {s: ResetLSTM.initial_carry(n, 16) for s in grammar.SKILLS}
    for frame, reset in enumerate([np.ones(n, bool), np.zeros(n, bool)]):
        image = jax.random.randint(jax.random.key(frame), (n, VIEW, VIEW, 3), 0, 3).astype(jnp.uint8)
        action, carry, _ = skills.act(skills.params, carry, image, choices, reset, jax.random.key(0),
                                      jnp.asarray(True))
        logits = {}
        for skill in grammar.SKILLS:
            expected[skill], logits[skill], _ = ActorCritic(SMALL).apply(
                params[skill], expected[skill], image[None], tokens, mask, choices[None], reset[None])
        for env, skill in enumerate(wanted):
            assert int(action[env]) == int(jnp.argmax(logits[skill][0, env]))
            for got, want in zip(carry, expected[skill]):
                np.testing.assert_allclose(got[env], want[env], rtol=1e-5, atol=1e-6)


def test_grouped_act_samples_what_all_four_skills_on_the_whole_batch_sample(tmp_path):
    """The benchmark's baseline (every skill on every env) and the grouped act draw the same
    sampled actions from one key and keep the same memory: same logits, same sampling call."""
    for i, s in enumerate(grammar.SKILLS):
        _skill_folder(tmp_path, s, SMALL, i)
    skills = frozen.load_skills(tmp_path)
    baseline = skill_act.all_four_act(skills)
    choices = np.array([grammar.index("goto", "red", "ball"), grammar.index("pickup", "green", "key")] * 5, np.int32)
    image = jax.random.randint(jax.random.key(1), (10, VIEW, VIEW, 3), 0, 3).astype(jnp.uint8)
    for key in range(3):
        args = (skills.params, skills.initial_carry(10), image, choices, np.ones(10, bool), jax.random.key(key),
                jnp.asarray(False))
        (a, carry_a, key_a), (b, carry_b, key_b) = baseline(*args), skills.act(*args)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(jax.random.key_data(key_a), jax.random.key_data(key_b))
        for x, y in zip(carry_a, carry_b):
            np.testing.assert_allclose(np.asarray(x), y, rtol=1e-5, atol=1e-6)


def test_the_skill_act_benchmark_refuses_bad_input(capsys):
    with pytest.raises(SystemExit) as exit_:
        skill_act.main(["--episodes", "0"])
    assert exit_.value.code == 2 and capsys.readouterr().err.count("\n") == 1


def test_skills_of_different_memory_sizes_are_refused(tmp_path):
    for i, s in enumerate(grammar.SKILLS):
        _skill_folder(tmp_path, s, dataclasses.replace(SMALL, memory=32 if s == "goto" else 16), i)
    with pytest.raises(ValueError, match="memory"):
        frozen.load_skills(tmp_path)


def test_a_skill_set_acts_at_its_own_temperature_unless_told_another(tmp_path):
    params = {s: _skill_folder(tmp_path, s, SMALL, i) for i, s in enumerate(grammar.SKILLS)}
    assert frozen.load_skills(tmp_path).temperature == 1.0  # no skills.json: the policies as trained
    (tmp_path / frozen.SET_FILE).write_text('{"temperature": 0.5}')
    skills = frozen.load_skills(tmp_path)
    assert skills.temperature == 0.5 and frozen.load_skills(tmp_path, 2.0).temperature == 2.0
    image = jax.random.randint(jax.random.key(5), (2, VIEW, VIEW, 3), 0, 3).astype(jnp.uint8)
    tokens, mask = frozen._goal_table()
    goal, reset = np.array([[grammar.index("goto", "red", "ball")] * 2], np.int32), np.ones((1, 2), bool)

    def logits(p):
        return ActorCritic(SMALL).apply(p, ResetLSTM.initial_carry(2, 16), image[None], tokens, mask, goal, reset)[1]

    cooled = skills.params[0]  # goto's, as loaded
    np.testing.assert_allclose(logits(cooled), logits(params["goto"]) / 0.5, rtol=1e-5, atol=1e-5)
    assert frozen.with_temperature(params["goto"], 1.0) is params["goto"]


@pytest.mark.parametrize("text", ['{"temperature": 0}', '{"temperature": -1}', '{"temperature": NaN}'])
def test_a_set_file_with_a_temperature_that_is_not_positive_is_refused(tmp_path, text):
    (tmp_path / frozen.SET_FILE).write_text(text)
    with pytest.raises(ValueError, match="positive"):
        frozen.set_temperature(tmp_path)
