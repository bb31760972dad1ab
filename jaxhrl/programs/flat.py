"""Train a flat baseline (the paper's section 5.2.1): recurrent PPO or A2C with the BabyAI "basic"
network on the full observation, one policy for the whole level, no skills and no planner.

Example: jaxhrl-flat --algo a2c --env BabyAI-GoToImpUnlock-v0 --frames 1000000 --run-dir runs/flat
The observation is the full grid [W, H, 3] as minigrid's FullyObsWrapper encodes it (the agent's
cell is (agent, red, direction)), plus the mission. The trainer, metrics (metrics.jsonl,
tensorboard/), checkpoints and --resume are the skill trainer's, in its flat mode. Evaluation:
greedy (argmax) actions on held-out episode seeds, every --log-interval frames. Prints the last
metrics line as JSON.
"""

from __future__ import annotations

from jaxhrl.programs import skills
from jaxhrl.runs import cli
from jaxhrl.skills.config import FlatTrainConfig


def main(args=None) -> dict:
    return skills.run(cli.parse(FlatTrainConfig, args, description=__doc__))


if __name__ == "__main__":
    main()
