"""The scoring backend (real SmolLM2 through llama.cpp) and the bot teacher's accuracy dial."""

import numpy as np
import pytest

from jaxhrl.env.envs import make_env, quiet_reset
from jaxhrl.teachers import answers, areas
from jaxhrl.teachers.bot import BotTeacher, bot_choice


def env_at(env_id, seed):
    env = make_env(env_id)
    quiet_reset(env, seed)
    return env


@pytest.mark.slow
def test_trie_scores_equal_one_candidate_at_a_time():
    from jaxhrl.teachers.scoring import ScoringBackend

    backend = ScoringBackend(n_threads=1, slots=2)
    env = env_at("BabyAI-GoToImpUnlock-v0", 2**31 + 1)
    system, user = areas.areas_system_prompt(), areas.areas_user_prompt(areas.areas_text(env), env.mission)
    cands = areas.candidate_choices(env)
    got, scores, n_prompt = backend.score(system, user, cands)
    assert got == cands and n_prompt > 100 and np.isfinite(scores).all()
    # Each candidate alone (no trie, one sequence) must score the same: the shared batch and
    # the KV sequences change nothing but the cost.
    for k in (0, len(cands) // 2, len(cands) - 1):
        alone = backend.score(system, user, [cands[k]])[1][0]
        assert alone == pytest.approx(scores[k], abs=0.02)  # batch shapes change float rounding, a wrong mask changes far more
    # A second, overlapping prompt reuses the prefix and scores as a fresh backend does.
    other = env_at("BabyAI-GoToImpUnlock-v0", 2**31 + 2)
    user2 = areas.areas_user_prompt(areas.areas_text(other), other.mission)
    reused = backend.score(system, user2, areas.candidate_choices(other))[1]
    assert backend.last_evaluated < n_prompt
    fresh = ScoringBackend(n_threads=1, slots=1).score(system, user2, areas.candidate_choices(other))[1]
    np.testing.assert_allclose(reused, fresh, atol=0.02)
    answer = backend.complete(system, user, choices=cands)
    assert answers.parse_answer(answer.text) == cands[int(np.argmax(scores))]
    backend.close()


def test_bot_accuracy_is_seeded_and_per_state():
    envs = [env_at("BabyAI-GoToImpUnlock-v0", 2**31 + i) for i in range(40)]
    oracle = [bot_choice(e) for e in envs]

    def labels(accuracy, seed, order):
        teacher = BotTeacher(accuracy=accuracy, seed=seed)
        keys = {i: teacher.observe(envs[i]) for i in order}
        return [int(teacher.lookup(np.array([keys[i]]))[0][0]) for i in range(len(envs))], teacher

    exact, _ = labels(1.0, 0, range(40))
    assert exact == [-1 if o is None else o for o in oracle]
    noisy, teacher = labels(0.5, 3, range(40))
    again, _ = labels(0.5, 3, reversed(range(40)))  # the same states in another order
    assert noisy == again
    assert noisy != labels(0.5, 4, range(40))[0]
    agree = np.mean([n == o for n, o in zip(noisy, oracle) if o is not None])
    assert 0.4 < agree < 0.95 and teacher.stats()["teacher/random"] > 5
    for env, label in zip(envs, noisy):  # a random label still names something on the grid
        assert label == -1 or label in areas.present_choices(env)
    assert all(label in areas.present_choices(e) or label == -1 for e, label in zip(envs, labels(0.0, 1, range(40))[0]))
    with pytest.raises(ValueError):
        BotTeacher(accuracy=1.5)


def test_bot_labels_outlive_the_teacher_in_their_file(tmp_path):
    """A resumed run looks its replay's states up by key: the labels must come back from the
    file without the states being asked again, and a file of another dial is refused."""
    from jaxhrl.teachers.store import ForeignLabels

    envs = [env_at("BabyAI-GoToImpUnlock-v0", 2**31 + i) for i in range(6)]
    path = str(tmp_path / "bot_labels.sqlite")
    first = BotTeacher(accuracy=0.5, seed=2, label_path=path)
    keys = np.array([first.observe(e) for e in envs])
    labels, has = first.lookup(keys)
    first.close()
    reopened = BotTeacher(accuracy=0.5, seed=2, label_path=path)
    again, again_has = reopened.lookup(keys)  # nothing observed: from the file alone
    np.testing.assert_array_equal(again, labels)
    np.testing.assert_array_equal(again_has, has)
    assert has.any() and reopened.stats()["teacher/labels"] == len(set(keys.tolist()))
    reopened.close()
    with pytest.raises(ForeignLabels):
        BotTeacher(accuracy=1.0, seed=2, label_path=path)
