import gymnasium as gym
import numpy as np
import pytest

from jaxhrl.env import envs, vocab

# Levels covering every BabyAI instruction kind (GoTo, Open, Pickup, PutNext, Seq/And/After, locations).
LEVELS = [
    "BabyAI-GoToObj-v0", "BabyAI-GoToImpUnlock-v0", "BabyAI-Open-v0", "BabyAI-PickupLoc-v0",
    "BabyAI-PutNextLocal-v0", "BabyAI-Synth-v0", "BabyAI-SynthSeq-v0", "BabyAI-BossLevel-v0",
    "BabyAI-GoToSeq-v0", "BabyAI-UnlockLocal-v0", "BabyAI-OpenDoorLoc-v0", "BabyAI-KeyCorridorS3R1-v0",
]


def test_vocabulary_is_a_fixed_constant():
    assert len(vocab.WORDS) == len(set(vocab.WORDS))
    assert vocab.VOCAB_SIZE == len(vocab.WORDS) + 2
    assert sorted(vocab.WORD_TO_ID.values()) == list(range(2, vocab.VOCAB_SIZE))
    before = dict(vocab.WORD_TO_ID)
    vocab.tokenize("frobnicate the zorb")  # unknown words must not grow the vocabulary
    assert vocab.WORD_TO_ID == before


def test_unknown_words_map_to_unk_and_padding_is_masked():
    tokens, mask = vocab.tokenize("Go to the RED ball, then zorb", max_len=10)
    assert tokens.dtype == np.int32 and mask.dtype == bool and tokens.shape == (10,)
    assert list(mask) == [True] * 7 + [False] * 3
    assert tokens[6] == vocab.UNK and tokens[7:].tolist() == [0, 0, 0]
    assert vocab.detokenize(tokens[:6]) == "go to the red ball then"


def test_too_long_mission_is_an_error_not_a_truncation():
    with pytest.raises(ValueError):
        vocab.tokenize("go " * 9, max_len=8)


def test_bucket_length():
    assert [vocab.bucket_length(n) for n in (1, 8, 9, 17, 64)] == [8, 8, 16, 32, 64]


@pytest.mark.parametrize("env_id", LEVELS)
def test_every_babyai_mission_word_is_in_the_vocabulary(env_id):
    env = gym.make(env_id).unwrapped
    for seed in range(15):
        mission = envs.quiet_reset(env, seed)["mission"]
        tokens, mask = vocab.tokenize(mission)
        assert vocab.UNK not in tokens[mask], mission
