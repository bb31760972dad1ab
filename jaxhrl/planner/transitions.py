"""The records the planner's parts pass around: what the planner sees of a state, and one ended
option (a planner transition). Produced by `options`, stored by `replay`, read by `training`."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class PlannerObs(NamedTuple):
    """What the planner sees of one state (host numpy; batched with a leading axis)."""

    grid: np.ndarray  # [W, H, 6] uint8, `envs.full_grid`
    tokens: np.ndarray  # [L] int32 mission tokens
    mask: np.ndarray  # [L] bool
    valid: np.ndarray  # [48] bool: the choice names something present in the grid


def stack(observations) -> PlannerObs:
    return PlannerObs(*(np.stack(parts) for parts in zip(*observations)))


class OptionEnd(NamedTuple):
    env: int
    obs: PlannerObs  # where the option started
    choice: int
    reward: float  # sum over the option of gamma^t r_t
    discount: float  # gamma^k
    next_obs: PlannerObs  # where it ended (the final state if truncated; unused if terminated)
    terminated: bool
    truncated: bool
    frames: int  # k
    achieved: bool  # the subgoal verifier held (or the episode ended in success)
    episode_return: float  # where the episode ended: its undiscounted return (else 0)
    success: bool  # the episode ended with the mission accomplished
