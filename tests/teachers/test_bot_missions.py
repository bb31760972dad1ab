"""The bot oracle on missions of several parts: it follows the level's verifier through "X, then
Y", "X after you Y" and "X and Y", and plans door goals with the doors as they are."""

import pytest
from support import oracle_choices_along_bot_play
from minigrid.envs.babyai.core.verifier import AndInstr, BeforeInstr, GoToInstr, ObjDesc, OpenInstr

from jaxhrl.env import envs, grammar
from jaxhrl.teachers import bot as bot_oracle


def _reset(env_id, words):
    """An env of ``env_id`` at the first held-out seed whose mission holds ``words``."""
    env = envs.make_env(env_id)
    for i in range(100):
        envs.quiet_reset(env, envs.eval_seed(i))
        if words in env.unwrapped.mission:
            return env
    raise AssertionError(f"no {env_id} mission with {words!r}")


def _play(env, steps=300):
    return oracle_choices_along_bot_play(env, steps)


def _doors(mission: str, after: bool) -> list[str]:
    """The door goals of "open the X door, then open the Y door" (or "... after you ...") in the
    order they must be done."""
    first, second = mission.split(" after you " if after else ", then ")
    return [second, first] if after else [first, second]


@pytest.mark.parametrize("env_id", ["BabyAI-OpenDoorsOrderN4-v0", "BabyAI-OpenTwoDoors-v0"])
def test_oracle_opens_the_doors_of_a_sequence_in_order(env_id):
    env = _reset(env_id, ", then ")
    want = [grammar.parse(part) for part in _doors(env.unwrapped.mission, after=False)]
    seen, reward = _play(env)
    assert reward > 0 and seen == want


def test_oracle_takes_the_part_after_you_first():
    env = _reset("BabyAI-OpenDoorsOrderN4-v0", " after you ")
    want = [grammar.parse(part) for part in _doors(env.unwrapped.mission, after=True)]
    seen, reward = _play(env)
    assert reward > 0 and seen == want


def test_oracle_moves_to_the_next_part_once_the_verifier_says_the_first_is_done():
    env = _reset("BabyAI-OpenDoorsOrderN4-v0", ", then ")
    first, second = (grammar.parse(p) for p in _doors(env.unwrapped.mission, after=False))
    key = bot_oracle.state_key(env)
    assert bot_oracle.bot_choice(env) == first
    env.unwrapped.instrs.a_done = "success"  # what the verifier holds once the first door is open
    assert bot_oracle.bot_choice(env) == second
    assert bot_oracle.state_key(env) != key  # same grid, other progress: another label


def test_oracle_plans_door_goals_with_the_doors_as_they_are():
    env = _reset("BabyAI-OpenDoorsOrderN4-v0", ", then ")
    doors = [c for c in env.unwrapped.grid.grid if c is not None and c.type == "door"]
    before = [(d.is_open, d.is_locked) for d in doors]
    first = grammar.parse(_doors(env.unwrapped.mission, after=False)[0])
    assert grammar.CHOICES[first].skill == "open" and bot_oracle.bot_choice(env) == first
    assert [(d.is_open, d.is_locked) for d in doors] == before  # read, not changed


def test_oracle_names_the_part_of_an_and_not_yet_done():
    env = _reset("BabyAI-GoToSeq-v0", "go to the grey ball and go to the yellow box")
    ball, box = grammar.parse("go to the grey ball"), grammar.parse("go to the yellow box")
    seen, reward = _play(env, steps=600)
    goals = [c for c in seen if grammar.CHOICES[c].skill == "goto"]  # doors opened on the way left out
    goals = [c for i, c in enumerate(goals) if not i or goals[i - 1] != c]
    assert reward > 0 and goals == [ball, box]  # the ball is never named again once reached


def test_remaining_parts_reads_the_verifier_flags():
    env = _reset("BabyAI-GoToSeq-v0", " and ")
    u = env.unwrapped
    a, b, c = (GoToInstr(ObjDesc("ball", "red")), GoToInstr(ObjDesc("key", "blue")),
               OpenInstr(ObjDesc("door", "green")))
    seq = BeforeInstr(AndInstr(a, b), c)
    seq.reset_verifier(u)
    assert bot_oracle.remaining_parts(seq) == [a, b, c]
    seq.instr_a.b_done = "success"
    assert bot_oracle.remaining_parts(seq) == [a, c]
    seq.a_done, seq.instr_a.a_done = "success", "success"
    assert bot_oracle.remaining_parts(seq) == [c]
    assert bot_oracle.remaining_parts(a) == [a]


def test_one_part_missions_keep_their_state_keys():
    env = _reset("BabyAI-GoToObj-v0", "go to")
    assert bot_oracle.mission_progress(env) == b""
