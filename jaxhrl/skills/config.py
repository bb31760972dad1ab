"""Configs of the policy trainer (`training.train`): a skill, or a flat baseline (a training mode
of the same trainer: one policy for a whole level, no skills and no planner)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Literal

from jaxhrl.env import envs, grammar
from jaxhrl.nets.actor_critic import NetworkConfig
from jaxhrl.rl import learners
from jaxhrl.rl.imitation import ImitationConfig
from jaxhrl.runs import config as run_config
from jaxhrl.skills.curriculum import CurriculumConfig

SKILLS = grammar.SKILLS


@dataclasses.dataclass(frozen=True)
class WarmStartConfig:
    run: pathlib.Path | None = None
    """Start a new run from the latest parameters of another run with the same --net (e.g.
    skills/goto for pickup), or the same plus a route planner (--net.plan-steps), which then
    starts adding nothing; the optimiser starts fresh and frames count from 0."""
    pickup_bias: float = 0.0
    """Added to the pickup action's logit bias after loading (to start pickup from goto's weights,
    which walk up to the goal but never press pickup)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class PolicyTrainConfig:
    """What every policy run needs; `SkillTrainConfig` and `FlatTrainConfig` add their own."""

    run_dir: pathlib.Path
    """Output folder: metrics.jsonl, tensorboard/, checkpoints/, config.json."""
    env: str | None
    """Gymnasium id of one level to train on, e.g. BabyAI-GoToObj-v0."""
    frames: int = 300_000
    """Environment frames to train for (with --resume: the new total)."""
    seed: int = 1
    """Seeds parameters, action sampling and every training episode's level."""
    algo: Literal["ppo", "a2c"] = "ppo"
    """Learner: recurrent PPO (Adam) or A2C (RMSprop)."""
    view: int = 11
    """Side of the egocentric partial view (odd); with --obs grid, the side of the square every
    grid is padded to (22 fits every BabyAI level)."""
    obs: Literal["view", "full", "grid"] = "view"
    """What the policy sees: the egocentric view; the full grid [W, H, 3] in minigrid's
    FullyObsWrapper style (the paper's flat baselines; needs --env); or grid: the whole grid as
    the planner sees it, padded to --view (any BabyAI grid; use --net.arch grid)."""
    log_interval: int = 25_600
    """Frames between log lines; each line comes with an evaluation and a checkpoint."""
    eval_episodes: int = 100
    """Held-out evaluation episodes per log interval."""
    eval_greedy: bool = False
    """Evaluate the argmax policy instead of the sampled one that is trained (greedy recurrent
    policies can loop where sampled ones do not)."""
    resume: bool = False
    """Continue from the latest checkpoint in run_dir (its saved config wins, except frames)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    overlap: bool = False
    """Collect the next rollout while the update runs (both cores busy; one-update policy lag)."""
    fast_obs: bool = True
    """Vectorised, bit-identical observations instead of minigrid's pure-Python code."""
    ppo: learners.PPOConfig = learners.PPOConfig()
    imitation: ImitationConfig = ImitationConfig()
    """Optional warm start by imitation of the BabyAI bot (off by default), then --algo."""
    a2c: learners.A2CConfig = learners.A2CConfig()
    net: NetworkConfig = NetworkConfig()
    warm_start: WarmStartConfig = WarmStartConfig()

    @property
    def learner(self):
        return self.ppo if self.algo == "ppo" else self.a2c

    @property
    def name(self) -> str:
        """What the run trains, for the progress bar."""
        return "flat"


@dataclasses.dataclass(frozen=True, kw_only=True)
class SkillTrainConfig(PolicyTrainConfig):
    skill: Literal["goto", "open", "pickup", "unlock"]
    """Which skill this run trains (the planner looks skills up by it, as the run folder's name)."""
    env: str | None = None
    """Gymnasium id of one level to train on, e.g. BabyAI-GoToObj-v0; omit it to train over the
    skill's curriculum of JaxHRL levels (jaxhrl/env/levels.py)."""
    curriculum: CurriculumConfig = CurriculumConfig()

    @property
    def name(self) -> str:
        return self.skill


@dataclasses.dataclass(frozen=True, kw_only=True)
class FlatTrainConfig(PolicyTrainConfig):
    """A flat baseline: one policy for the whole level, on the full grid by default, evaluated
    greedily (the paper's flat PPO/A2C baselines)."""

    env: str
    """Gymnasium id of the level, e.g. BabyAI-GoToImpUnlock-v0."""
    frames: int = 1_000_000
    """Environment frames to train for (with --resume: the new total)."""
    obs: Literal["view", "full"] = "full"
    """What the policy sees: the full grid [W, H, 3] as minigrid's FullyObsWrapper encodes it
    (the agent's cell is (agent, red, direction)), or the egocentric view."""
    eval_greedy: bool = True
    """Evaluate the argmax policy (the paper's protocol); --no-eval-greedy samples actions."""


def network_config(cfg: PolicyTrainConfig) -> NetworkConfig:
    """cfg.net, with the 4 state ids the full observation's agent cell (direction 0..3) needs, or
    the grid observation's 16 (direction and what is carried)."""
    if cfg.obs == "grid":
        return dataclasses.replace(cfg.net, state_ids=max(cfg.net.state_ids, envs.GRID_STATE_IDS))
    if cfg.obs == "full":
        return dataclasses.replace(cfg.net, state_ids=max(cfg.net.state_ids, 4))
    return cfg.net


def image_shape(cfg: PolicyTrainConfig) -> tuple[int, int]:
    """(width, height) of the policy's image: the view, or the level's grid for the full observation."""
    if cfg.obs == "full":
        env = envs.make_env(cfg.env, cfg.view)
        return env.width, env.height
    return cfg.view, cfg.view


def read_config(run_dir) -> PolicyTrainConfig:
    """The config of a policy run folder (a skill's, or a flat baseline's)."""
    data = run_config.load_json(run_dir)
    cls = SkillTrainConfig if "skill" in data else FlatTrainConfig
    return run_config.load(cls, run_dir)
