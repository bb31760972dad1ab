"""Train a flat baseline (the paper's section 5.2.1): recurrent PPO or A2C with the BabyAI "basic"
network on the full observation, one policy for the whole level, no skills and no planner.

Example: python train/flat.py --algo a2c --env BabyAI-GoToImpUnlock-v0 --frames 1000000 --run-dir runs/flat
The observation is the full grid [W, H, 3] as minigrid's FullyObsWrapper encodes it (the agent's
cell is (agent, red, direction)), plus the mission. The engine, metrics (metrics.jsonl,
tensorboard/), checkpoints and --resume are train/skills.py's: this is `train/skills.py --skill
flat --obs full --eval-greedy` with the flat runs' defaults. Evaluation: greedy (argmax) actions
on held-out episode seeds, every --log-interval frames. Prints the last metrics line as JSON.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Literal

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # runnable from a checkout

from jaxhrl import cli, learners  # noqa: E402
from jaxhrl.networks import NetworkConfig  # noqa: E402
from jaxhrl.skill_training import SkillTrainConfig  # noqa: E402


@dataclasses.dataclass(frozen=True)
class FlatConfig:
    env: str
    """Gymnasium id of the level, e.g. BabyAI-GoToImpUnlock-v0."""
    run_dir: pathlib.Path
    """Output folder: metrics.jsonl, tensorboard/, checkpoints/, config.json."""
    algo: Literal["ppo", "a2c"] = "ppo"
    """Learner: recurrent PPO (Adam) or A2C (RMSprop)."""
    frames: int = 1_000_000
    """Environment frames to train for (with --resume: the new total)."""
    seed: int = 1
    """Seeds parameters, action sampling and every training episode's level."""
    log_interval: int = 25_600
    """Frames between log lines; each comes with an evaluation and a checkpoint."""
    eval_episodes: int = 100
    """Held-out evaluation episodes per log interval."""
    eval_greedy: bool = True
    """Evaluate the argmax policy (the benchmark's protocol); --no-eval-greedy samples actions."""
    resume: bool = False
    """Continue from the latest checkpoint in run_dir (its saved config wins, except frames)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    ppo: learners.PPOConfig = learners.PPOConfig()
    a2c: learners.A2CConfig = learners.A2CConfig()
    net: NetworkConfig = NetworkConfig()
    """The basic network; its state ids become 4 for the full observation's agent cell."""


def to_skill_config(cfg: FlatConfig) -> SkillTrainConfig:
    return SkillTrainConfig(
        skill="flat", obs="full", env=cfg.env, run_dir=cfg.run_dir, frames=cfg.frames, seed=cfg.seed,
        algo=cfg.algo, log_interval=cfg.log_interval, eval_episodes=cfg.eval_episodes,
        eval_greedy=cfg.eval_greedy, resume=cfg.resume, progress=cfg.progress, ppo=cfg.ppo, a2c=cfg.a2c,
        net=cfg.net)


def main(args=None) -> dict:
    cfg = cli.parse(FlatConfig, args, description=__doc__)
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    import skills

    return skills.run(to_skill_config(cfg))  # the skill engine's checks, training and output


if __name__ == "__main__":
    main()
