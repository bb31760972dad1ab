"""The mission teacher: the mission's own goal as the label of every state, kept across a resume."""

from jaxhrl.env import envs, grammar
from jaxhrl.teachers.factory import make_teacher
from jaxhrl.teachers.cache import LLMConfig
from jaxhrl.teachers.mission import MISSION_LABEL_FILE, mission_choice


def test_one_part_missions_name_their_choice_and_others_none():
    assert mission_choice("go to a red ball") == grammar.index("goto", "red", "ball")
    assert mission_choice("pick up the grey box") == grammar.index("pickup", "grey", "box")
    assert mission_choice("open the blue door") == grammar.index("open", "blue", "door")
    assert mission_choice("go to the red ball, then open a blue door") is None


def test_every_state_gets_the_missions_goal_and_a_resumed_run_still_has_it(tmp_path):
    env = envs.make_env("BabyAI-GoToImpUnlock-v0")
    env.reset(seed=4)
    teacher = make_teacher("mission", LLMConfig(), tmp_path)
    key = teacher.observe(env, query=True)
    labels, has = teacher.lookup([key])
    assert has[0] and labels[0] == mission_choice(env.unwrapped.mission)
    assert teacher.ask(env) == labels[0]
    teacher.close()
    assert (tmp_path / MISSION_LABEL_FILE).exists()
    again = make_teacher("mission", LLMConfig(), tmp_path)
    labels, has = again.lookup([key])
    assert has[0] and labels[0] == mission_choice(env.unwrapped.mission)
    assert again.stats()["teacher/labels"] == 1.0
    again.close()
