"""How a teacher's answer is read (text to choice), and the grammar and JSON schemas that hold a
model to the 48 answers."""

from __future__ import annotations

import json
import re

from jaxhrl.env import grammar

_SKILL_NUMBER = {skill: i for i, skill in enumerate(grammar.SKILLS)}
GOALS = tuple(choice.text for choice in grammar.CHOICES)
_FENCE = re.compile(r"^```(?:json)?\s*(.*?)\s*```$", re.S)
_ARTICLE = re.compile(r"\b(?:a|an)\b")


def parse_answer(text: str | None) -> int | None:
    """A teacher's answer -> choice index, or None if it is not a valid answer.

    Strict: one JSON object (a Markdown code fence around it is tolerated, chat models add one)
    whose "goal" is one of the 48 goals after case and punctuation normalisation; a "skill", if
    given, must be that goal's skill number (a mismatch means the model is confused: no label)."""
    if not isinstance(text, str):
        return None
    text = text.strip()
    fenced = _FENCE.match(text)
    try:
        answer = json.loads(fenced.group(1) if fenced else text)
    except (ValueError, RecursionError):
        return None
    if not isinstance(answer, dict) or not isinstance(answer.get("goal"), str):
        return None
    # Servers that ignore the schema often write BabyAI's own "a"/"an" for "the": the same goal.
    index = grammar.parse(_ARTICLE.sub("the", grammar.normalise(answer["goal"])))
    if index is None:
        return None
    if "skill" in answer:
        skill = answer["skill"]
        if isinstance(skill, str) and skill.strip().isdigit():
            skill = int(skill)
        if isinstance(skill, bool) or not isinstance(skill, int):
            return None
        if skill != _SKILL_NUMBER[grammar.CHOICES[index].skill]:
            return None
    return index


def answer_text(index: int) -> str:
    """The canonical answer for a choice (what the grammar generates), for tests and fakes."""
    choice = grammar.CHOICES[index]
    return json.dumps({"goal": choice.text, "skill": _SKILL_NUMBER[choice.skill]})


def _gbnf_alt(words: tuple[str, ...]) -> str:
    return " | ".join(f'"{w}"' for w in words)


# Exactly the 48 answers, goal first, as llama.cpp GBNF.
GBNF = "\n".join((
    'root ::= "{\\"goal\\": \\"" ( g0 | g1 | g2 | g3 ) "}"',
    'g0 ::= "go to the " color " " type "\\", \\"skill\\": 0"',
    'g1 ::= "open the " color " door\\", \\"skill\\": 1"',
    'g2 ::= "pick up the " color " " type "\\", \\"skill\\": 2"',
    'g3 ::= "unlock the " color " door\\", \\"skill\\": 3"',
    f"color ::= {_gbnf_alt(grammar.COLORS)}",
    f"type ::= {_gbnf_alt(grammar.TYPES)}",
))


def _schema_branch(skill: str) -> dict:
    goals = [c.text for c in grammar.CHOICES if c.skill == skill]
    return {"type": "object",
            "properties": {"goal": {"type": "string", "enum": goals},
                           "skill": {"type": "integer", "enum": [_SKILL_NUMBER[skill]]}},
            "required": ["goal", "skill"], "additionalProperties": False}


# The same 48 answers as JSON schema, for OpenAI-compatible servers. llama.cpp's server turns an
# anyOf of per-skill objects into an equally tight grammar. OpenAI's strict mode wants an object at
# the root, so it gets FLAT_SCHEMA (goal enum; the skill is checked client-side by parse_answer).
SCHEMA = {"anyOf": [_schema_branch(skill) for skill in grammar.SKILLS]}
FLAT_SCHEMA = {"type": "object",
               "properties": {"goal": {"type": "string", "enum": list(GOALS)},
                              "skill": {"type": "integer", "enum": list(range(len(grammar.SKILLS)))}},
               "required": ["goal", "skill"], "additionalProperties": False}


# ---------------------------------------------------------------- state by reachability
