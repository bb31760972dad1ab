"""Imitation of the BabyAI bot (DAgger, behaviour cloning) as a jitted update, run before PPO as
a warm start; its rollouts are collected as PPO's are (`learners`)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp

from jaxhrl.rl.agent import Rollout, gae, make_sequences
from jaxhrl.rl.learners import A2CConfig, PPOConfig, minibatch_sgd


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    """Warm start by imitation of the BabyAI bot (DAgger), before PPO; rollouts as PPO's (--ppo.*)."""

    frames: int = 0
    """Frames of imitation at the start of the run (0: PPO only, the paper's method)."""
    expert_start: float = 1.0
    """Fraction of episodes the bot drives at the start (the learner drives the rest; the bot
    labels every step either way): 1 is behaviour cloning, 0 is pure DAgger."""
    expert_end: float = 0.0
    """Fraction of bot-driven episodes at the end of the imitation frames (linear in between)."""
    epochs: int = 4
    """Passes over each rollout."""
    minibatches: int = 2
    """Minibatches per epoch, split over the (env, chunk) sequences."""
    value_coef: float = 0.5
    """Weight of the critic's loss (trained on the rollouts' returns, so PPO starts with a critic)."""
    entropy_coef: float = 0.0
    """Weight of an entropy bonus (none: the bot's choice is the target)."""
    bot_time_limit: float = 0.5
    """Seconds per bot step before it is abandoned (its replan can loop forever)."""
    demo_frames: int = 0
    """Before the online phase: behaviour cloning on this many frames of offline demonstrations
    of the route expert (`skills.demos`; needs --obs grid, --imitation.expert route and --env;
    0: none). They count as frames of the run."""
    demo_envs: tuple[str, ...] = ()
    """Levels the demonstrations come from, the frames split equally among them (e.g. the skill's
    far level and its midway levels of the test levels); none: --env."""
    demo_epochs: int = 4
    """Passes over the demonstrations."""
    demo_noise: float = 0.25
    """Probability of a random move instead of the expert's while demonstrating (the label stays
    the expert's): states just off its route, where a learner drifts."""
    demo_noise_actions: int = 3
    """The random action is drawn from minigrid's first this many actions: 3 moves (left, right,
    forward); 6 adds pickup, drop and toggle, so that the demonstrations also show the expert
    putting down an object it would never have picked up, fetching a key it dropped, and
    reopening a door it closed: the mistakes a sampling learner makes with its hands."""
    demo_batch: int = 256
    """Frames per cloning step."""
    demo_lr_decay: bool = False
    """Clone with a learning rate that falls from the learner's (--ppo.lr or --a2c.lr) to 0 by a
    cosine over the epochs (fresh Adam moments) instead of the constant one; the online phase
    keeps its own optimiser."""
    demo_workers: int = 2
    """Processes generating the demonstrations."""
    dagger_frames: int = 0
    """One round of DAgger with aggregation before cloning: this many frames on the same levels
    driven by the run's starting policy (the warm start; its actions sampled, as at evaluation),
    every state labelled by the expert, added to the demonstrations; cloning then runs on both
    (kept in the run folder as dagger.npz; 0: none)."""
    expert: Literal["bot", "route"] = "bot"
    """bot: the BabyAI bot, knowing what the agent has seen (or, with a whole-grid observation,
    the whole region). route: the shortest-route expert (`env.route`), for a whole-grid
    observation only: a function of the state, ~5x cheaper per label than the bot."""

    def expert_fraction(self, frames: int) -> float:
        done = min(frames / self.frames, 1.0) if self.frames else 1.0
        return self.expert_start + (self.expert_end - self.expert_start) * done


def bc_loss(params, apply_fn, seqs, goal_tokens, goal_mask, cfg: ImitationConfig):
    """Cross-entropy to the expert's action on steps it labelled, plus the critic's loss."""
    _, logits, value = apply_fn(params, seqs.carry, seqs.image, goal_tokens, goal_mask, seqs.goal_index,
                                seqs.reset)
    log_probs = jax.nn.log_softmax(logits)
    labelled = seqs.expert_action >= 0
    count = jnp.maximum(labelled.sum(), 1)
    target = jnp.maximum(seqs.expert_action, 0)
    nll = -jnp.take_along_axis(log_probs, target[..., None], -1)[..., 0]
    policy_loss = jnp.where(labelled, nll, 0.0).sum() / count
    value_loss = 0.5 * ((value - seqs.target) ** 2).mean()
    entropy = -(jnp.exp(log_probs) * log_probs).sum(-1).mean()
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    accuracy = jnp.where(labelled, jnp.argmax(logits, -1) == target, False).sum() / count
    return loss, {"loss": loss, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
                  "expert_accuracy": accuracy, "labelled": labelled.mean()}


def make_bc_update(cfg: ImitationConfig, rollout_cfg: PPOConfig | A2CConfig):
    """Jitted ``update(state, rollout, key)`` like `make_ppo_update`'s, on rollouts that carry
    ``expert_action``; the critic's targets are GAE returns of the rollout (``rollout_cfg``'s
    gamma, lambda and recurrence)."""
    sgd = minibatch_sgd(lambda *args: bc_loss(*args, cfg), cfg.epochs, cfg.minibatches)

    def update(state, rollout: Rollout, key):
        adv = gae(rollout.reward, rollout.done, rollout.value, rollout.last_value, rollout_cfg.gamma,
                  rollout_cfg.gae_lambda)
        seqs = make_sequences(rollout, adv, rollout_cfg.recurrence)
        return sgd(state, seqs, rollout.goal_tokens, rollout.goal_mask, key)

    return jax.jit(update, donate_argnums=0)
