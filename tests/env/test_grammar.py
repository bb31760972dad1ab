import pytest

from jaxhrl.env import grammar, verifiers, vocab


def test_48_choices_in_the_documented_order():
    assert grammar.NUM_CHOICES == 48
    expected = {
        0: "go to the red ball", 5: "go to the grey ball", 6: "go to the red box", 12: "go to the red key",
        17: "go to the grey key", 18: "open the red door", 23: "open the grey door",
        24: "pick up the red ball", 41: "pick up the grey key", 42: "unlock the red door",
        47: "unlock the grey door",
    }
    for i, text in expected.items():
        assert grammar.CHOICES[i].text == text
    for skill, start, size in (("goto", 0, 18), ("open", 18, 6), ("pickup", 24, 18), ("unlock", 42, 6)):
        assert grammar.skill_choices(skill) == list(range(start, start + size))
    assert grammar.index("pickup", "blue", "box") == 24 + 2 + 6 * 1


def test_parse_round_trips_and_normalises():
    for i, choice in enumerate(grammar.CHOICES):
        assert grammar.parse(choice.text) == i
    assert grammar.parse("  Go to the RED ball. ") == 0
    assert grammar.parse("unlock, the Grey door!") == 47


@pytest.mark.parametrize("text", ["go to a red ball", "open the red ball", "pick up the red door", "",
                                  "go to the red ball and open the red door", "unlock the door"])
def test_parse_rejects_anything_outside_the_grammar(text):
    assert grammar.parse(text) is None


def test_every_goal_word_is_in_the_fixed_vocabulary():
    for choice in grammar.CHOICES:
        tokens, mask = vocab.tokenize(choice.text)
        assert vocab.UNK not in tokens[mask]


def _env_facing(obj, carrying=None):
    from jaxhrl.env import envs

    env = envs.make_env("JaxHRL-Goto-1x1-N0-v0")
    envs.quiet_reset(env, 0)
    env.grid.set(*env.front_pos, obj)
    env.carrying = carrying
    return env


def test_verifiers_on_hand_made_states():
    from minigrid.core.world_object import Ball, Door, Key

    env = _env_facing(Ball("red"))
    assert verifiers.achieved(env, grammar.index("goto", "red", "ball"))
    assert not verifiers.achieved(env, grammar.index("goto", "blue", "ball"))
    assert not verifiers.achieved(env, grammar.index("pickup", "red", "ball"))

    env = _env_facing(None, carrying=Key("green"))
    assert verifiers.achieved(env, grammar.index("pickup", "green", "key"))
    assert not verifiers.achieved(env, grammar.index("pickup", "green", "ball"))

    env = _env_facing(Door("blue", is_open=False))
    assert not verifiers.achieved(env, grammar.index("open", "blue", "door"))
    env.grid.get(*env.front_pos).is_open = True
    assert verifiers.achieved(env, grammar.index("open", "blue", "door"))
    assert not verifiers.achieved(env, grammar.index("unlock", "blue", "door"))  # no key in hand
    env.carrying = Key("blue")
    assert verifiers.achieved(env, grammar.index("unlock", "blue", "door"))
    assert not verifiers.achieved(env, grammar.index("open", "red", "door"))
    env.grid.set(0, 1, Door("blue", is_locked=True))  # the blue door meant is still locked elsewhere
    assert not verifiers.achieved(env, grammar.index("unlock", "blue", "door"))
    assert verifiers.achieved(env, grammar.index("open", "blue", "door"))
