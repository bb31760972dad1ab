"""One fixed mission vocabulary for every BabyAI level (and the stock MiniGrid missions).

The vocabulary is a constant: it never grows at run time, so token ids mean the same thing in every
skill, planner and checkpoint. Unknown words map to ``UNK`` rather than to new ids; a test samples
many BabyAI levels and checks that none of their missions produces ``UNK``.
"""

from __future__ import annotations

import re

import numpy as np

PAD, UNK = 0, 1

COLORS = ("red", "green", "blue", "purple", "yellow", "grey")  # minigrid COLOR_TO_IDX order
OBJECT_TYPES = ("ball", "box", "key", "door")

_WORDS = (
    # BabyAI instruction grammar (minigrid.envs.babyai.core.verifier) and our skill grammar
    "go", "to", "the", "a", "open", "pick", "up", "put", "next", "unlock", "and", "then",
    "after", "you", "object", "on", "your", "left", "right", "in", "front", "of", "behind",
    *COLORS,
    *OBJECT_TYPES,
    # stock MiniGrid missions (minigrid.envs.*)
    "get", "green", "goal", "square", "avoid", "lava", "find", "opening", "fetch", "must",
    "matching", "at", "end", "hallway", "near", "use", "reach", "traverse", "rooms",
)

# Deduplicated, order-preserving: position + 2 is the token id (0 is padding, 1 unknown).
WORDS: tuple[str, ...] = tuple(dict.fromkeys(_WORDS))
WORD_TO_ID: dict[str, int] = {w: i + 2 for i, w in enumerate(WORDS)}
VOCAB_SIZE = len(WORDS) + 2

# Long enough for the longest LevelGen mission (four PutNext clauses with locations).
MAX_MISSION_LEN = 64


def split_words(mission: str) -> list[str]:
    """Lower-case words; punctuation (the comma in "x, then y") is dropped."""
    return re.findall(r"[a-z]+", mission.lower())


def tokenize(mission: str, max_len: int = MAX_MISSION_LEN) -> tuple[np.ndarray, np.ndarray]:
    """Mission string -> (tokens int32 [max_len], mask bool [max_len]), right-padded with PAD."""
    ids = [WORD_TO_ID.get(w, UNK) for w in split_words(mission)]
    if len(ids) > max_len:
        raise ValueError(f"mission has {len(ids)} words, more than max_len={max_len}: {mission!r}")
    tokens = np.zeros(max_len, np.int32)
    tokens[: len(ids)] = ids
    return tokens, tokens != PAD


def detokenize(tokens: np.ndarray) -> str:
    """Inverse of `tokenize` up to punctuation and unknown words."""
    return " ".join(WORDS[t - 2] if t >= 2 else "<unk>" for t in map(int, tokens) if t != PAD)


def bucket_length(length: int, minimum: int = 8) -> int:
    """Smallest power of two >= length (and >= minimum): padded shapes, so few recompiles."""
    size = minimum
    while size < length:
        size *= 2
    return size


def trim(tokens: np.ndarray, mask: np.ndarray):
    """Cut padding down to a bucketed length: the goal GRU then runs ~L_mission steps, not 64."""
    length = bucket_length(int(mask.sum(-1).max(initial=1)))
    return tokens[..., :length], mask[..., :length]
