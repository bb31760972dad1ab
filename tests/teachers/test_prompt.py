"""State-to-text rendering, the answer parser, and the GBNF/JSON-schema constraints."""

import json
import re

import pytest
from minigrid.core.world_object import Ball, Door, Key

from jaxhrl.env import grammar
from jaxhrl.env.envs import make_env, quiet_reset
from jaxhrl.teachers import answers, areas, prompt


@pytest.fixture(scope="module")
def impunlock():
    env = make_env("BabyAI-GoToImpUnlock-v0")
    quiet_reset(env, 1)
    return env


def test_3x3_level_names_every_room_door_and_object(impunlock):
    text = prompt.state_text(impunlock)
    assert text.startswith("There are 9 rooms in 3 rows and 3 columns, each with 6 by 6 floor cells.")
    assert [f"Room ({r}, {c}):" for r in range(3) for c in range(3)] == re.findall(r"Room \(\d, \d\):", text)
    # seed 1: room (0, 0) has a locked grey door to (0, 1) and a
    # closed purple door to (1, 0); every door appears in both rooms it joins, and every door line
    # says "room" (the original's top-wall lines did not).
    assert "A locked grey door on the right wall leads to room (0, 1)." in text
    assert "A closed purple door on the bottom wall leads to room (1, 0)." in text
    assert "A closed purple door on the top wall leads to room (0, 0)." in text
    assert "A red ball at row 3, column 1." in text
    doors = sum(isinstance(impunlock.grid.get(x, y), Door) for x in range(22) for y in range(22))
    assert text.count(" door on the ") == 2 * doors
    assert "7 by 7" not in text
    assert text.splitlines()[-1] == "The agent is in room (1, 1) at row 1, column 4, facing east (right). " \
                                    "It is carrying nothing."


def test_open_door_carried_object_and_doorway():
    env = make_env("BabyAI-GoToImpUnlock-v0")
    quiet_reset(env, 1)
    door = env.grid.get(7, 1)  # the locked grey door of room (0, 0)
    door.is_locked, door.is_open = False, True
    env.carrying = Key("yellow")
    text = prompt.state_text(env)
    assert "An open grey door on the right wall leads to room (0, 1)." in text
    assert text.endswith("It is carrying a yellow key.")
    assert "carrying yellow key" in prompt.state_text(env, compact=True)
    env.agent_pos = (7, 1)  # in the doorway
    assert "in a doorway between rooms (0, 0) and (0, 1)" in prompt.state_text(env)
    assert "standing on an open grey door" in prompt.state_text(env)


def test_one_room_level_and_objects_read_from_the_grid():
    env = make_env("BabyAI-GoToObj-v0")
    quiet_reset(env, 3)
    text = prompt.state_text(env)
    assert text.startswith("There is one room of 6 by 6 floor cells.")
    assert "Room (0, 0):" in text and "doors" not in text
    env.grid.set(2, 2, Ball("purple"))  # an object that is not in room.objs still shows
    assert "A purple ball at row 2, column 2." in prompt.state_text(env)
    assert prompt.state_text(env, compact=True).startswith("1 room of 6x6 cells")


def test_non_22x22_levels():
    env = make_env("BabyAI-UnlockPickup-v0")  # 1 x 2 rooms, 11 x 6 grid
    quiet_reset(env, 3)
    text = prompt.state_text(env)
    assert text.startswith("There are 2 rooms in 1 row and 2 columns, each with 4 by 4 floor cells.")
    assert "A locked green door on the right wall leads to room (0, 1)." in text
    assert "A locked green door on the left wall leads to room (0, 0)." in text
    env = make_env("JaxHRL-Goto-1x2-N2-v0")
    quiet_reset(env, 0)
    assert "Room (0, 1):" in prompt.state_text(env)
    env = make_env("MiniGrid-DoorKey-5x5-v0")  # no room grid: one room, the door inside it
    quiet_reset(env, 3)
    assert "A locked yellow door at row 1, column 2." in prompt.state_text(env)


def test_prompt_layout_constant_first_state_then_mission_last(impunlock):
    system, user = prompt.messages(impunlock)
    assert system == prompt.system_prompt() and prompt.state_text(impunlock) not in system
    assert user == prompt.state_text(impunlock) + "\nYour mission is: go to the yellow box."
    for line in ("go to the [color] [type]", "open the [color] door", "pick up the [color] [type]",
                 "unlock the [color] door", "red, green, blue, purple, yellow, grey", "ball, box, key"):
        assert line in system
    for compact in (False, True):  # the format is described, never exemplified
        assert not re.search(r"\{[^}]*goal", prompt.system_prompt(compact))
        assert not any(c.text in prompt.system_prompt(compact) for c in grammar.CHOICES)


def test_compact_is_shorter_and_keys_are_stable(impunlock):
    verbose, compact = prompt.state_text(impunlock), prompt.state_text(impunlock, compact=True)
    assert len(compact) < 0.6 * len(verbose)
    assert len(prompt.system_prompt(True)) < len(prompt.system_prompt(False))
    key = prompt.key_of(verbose, impunlock.mission)
    assert isinstance(key, int) and -2**63 <= key < 2**63
    assert key == prompt.key_of(verbose, impunlock.mission)
    assert key != prompt.key_of(verbose, "go to the red ball")
    assert key != prompt.key_of(compact, impunlock.mission)
    assert prompt.key_of("ab", "c") != prompt.key_of("a", "bc")


def test_key_of_is_a_fixed_function():
    # sha256("state\0mission")[:8] as little-endian int64: the label files of earlier runs stay valid.
    assert prompt.key_of("state", "mission") == prompt.key_of("state", "mission")
    import hashlib
    import struct
    digest = hashlib.sha256(b"state\0mission").digest()
    assert prompt.key_of("state", "mission") == struct.unpack("<q", digest[:8])[0]


@pytest.mark.parametrize("text, expected", [
    ('{"goal": "pick up the red key", "skill": 2}', grammar.index("pickup", "red", "key")),
    ('{"goal": "Pick up the RED key."}', grammar.index("pickup", "red", "key")),
    ('  {"skill": "1", "goal": "open the blue door"} ', grammar.index("open", "blue", "door")),
    ('```json\n{"goal": "unlock the grey door", "skill": 3}\n```', grammar.index("unlock", "grey", "door")),
    ('{"goal": "go to the green ball", "skill": 2}', None),  # skill contradicts the goal
    ('{"goal": "go to the green ball", "skill": true}', None),
    ('{"goal": "go to a green ball"}', 1),  # BabyAI's article: the same goal
    ('{"goal": "go to the pink ball"}', None),
    ('{"goal": "open the red box"}', None),
    ("{ skill : 0, goal : 'go to the red box' }", None),  # the paper's example is not JSON
    ('{"skill": 0}', None), ('["go to the red box"]', None), ("go to the red box", None),
    ('{"goal": "go to the red box"} trailing', None), ("", None), (None, None), ("[" * 5000, None),
])
def test_parse_answer(text, expected):
    assert answers.parse_answer(text) == expected


def test_answer_text_round_trips_all_48():
    assert [answers.parse_answer(answers.answer_text(i)) for i in range(grammar.NUM_CHOICES)] == \
        list(range(grammar.NUM_CHOICES))


def _gbnf_language(gbnf: str) -> set[str]:
    """Every string a small, non-recursive GBNF grammar generates (an independent reading)."""
    rules = {}
    for line in gbnf.splitlines():
        name, body = line.split(" ::= ")
        rules[name] = body

    def expand(expr: str) -> set[str]:
        tokens = re.findall(r'"(?:[^"\\]|\\.)*"|[()|]|[a-z0-9]+', expr)
        alternatives, current, i = [], [""], 0
        while i < len(tokens):
            tok = tokens[i]
            if tok == "|":
                alternatives += current
                current = [""]
            elif tok == "(":
                depth, j = 1, i + 1
                while depth:
                    depth += {"(": 1, ")": -1}.get(tokens[j], 0)
                    j += 1
                inner = expand(" ".join(tokens[i + 1:j - 1]))
                current = [a + b for a in current for b in inner]
                i = j - 1
            elif tok.startswith('"'):
                current = [a + json.loads(tok) for a in current]
            else:
                current = [a + b for a in current for b in expand(rules[tok])]
            i += 1
        return set(alternatives + current)

    return expand(rules["root"])


def test_gbnf_admits_exactly_the_48_answers():
    language = _gbnf_language(answers.GBNF)
    assert language == {answers.answer_text(i) for i in range(grammar.NUM_CHOICES)}
    assert all(json.loads(s)["goal"] == grammar.CHOICES[answers.parse_answer(s)].text for s in language)


def test_schemas_admit_exactly_the_48_goals():
    branches = answers.SCHEMA["anyOf"]
    pairs = {(g, b["properties"]["skill"]["enum"][0]) for b in branches for g in b["properties"]["goal"]["enum"]}
    assert pairs == {(c.text, grammar.SKILLS.index(c.skill)) for c in grammar.CHOICES}
    assert all(b["additionalProperties"] is False and b["required"] == ["goal", "skill"] for b in branches)
    assert answers.FLAT_SCHEMA["properties"]["goal"]["enum"] == [c.text for c in grammar.CHOICES]
    assert list(answers.FLAT_SCHEMA["properties"]) == ["goal", "skill"]  # goal first here too


def test_areas_text_calls_an_object_the_missions_only_while_no_copy_is_in_reach():
    from minigrid.core.world_object import Box

    from jaxhrl.env.reachability import reachable_cells

    env = make_env("BabyAI-GoToImpUnlock-v0")
    for seed in range(50):
        quiet_reset(env, seed)
        u = env.unwrapped
        text = areas.areas_text(env)
        behind = re.search(r"Behind the locked (\w+) door: (\w+) (ball|box|key)", text)
        if behind and " ".join(behind.groups()[1:]) not in text.split("Reachable objects: ")[1].splitlines()[0]:
            break  # an object behind the door with no copy in reach
    door, color, kind = behind.groups()
    u.mission = f"go to a {color} {kind}"
    claim = f"The {color} {kind} of the mission is behind the locked {door} door."
    assert claim in areas.areas_text(env)
    free = sorted(c for c in reachable_cells(env) if u.grid.get(*c) is None and c != tuple(u.agent_pos))
    u.grid.set(*free[0], {"ball": Ball, "box": Box, "key": Key}[kind](color))  # a copy in reach
    text = areas.areas_text(env)
    assert claim not in text and "of the mission" not in text
    assert f"{color} {kind}" in text.split("Reachable objects: ")[1].splitlines()[0]
