"""Host rollout loop: one jitted `act` call per step over a `VecEnv`, numpy buffers in between."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.env import envs, vocab
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.actor_critic import ResetLSTM
from jaxhrl.rl.agent import Rollout


@dataclasses.dataclass
class EpisodeStats:
    """Episodes finished since the last `pop` (host lists)."""

    returns: list = dataclasses.field(default_factory=list)
    lengths: list = dataclasses.field(default_factory=list)
    successes: list = dataclasses.field(default_factory=list)

    def pop(self) -> dict:
        out = {}
        if self.returns:
            out = {
                "train/return_mean": float(np.mean(self.returns)),
                "train/length_mean": float(np.mean(self.lengths)),
                "train/success_rate": float(np.mean(self.successes)),
                "train/episodes": len(self.returns),
            }
        self.returns, self.lengths, self.successes = [], [], []
        return out


@dataclasses.dataclass
class _TimeLimitEnds:
    """Final observations (and LSTM carries) of episodes cut by the time limit during a rollout,
    valued in one network call at its end, not one call per such step."""

    t: list = dataclasses.field(default_factory=list)
    env: list = dataclasses.field(default_factory=list)
    rows: list = dataclasses.field(default_factory=list)  # (image, tokens, mask, c, h) per step

    def add(self, t: int, envs_cut: np.ndarray, final_obs, carry):
        self.t.append(np.full(len(envs_cut), t))
        self.env.append(envs_cut)
        c, h = (np.asarray(x)[envs_cut] for x in carry)
        self.rows.append((final_obs.image[envs_cut], final_obs.tokens[envs_cut], final_obs.mask[envs_cut], c, h))

    def index(self):
        """(t, env) index arrays of the cut episodes, in `values` order."""
        return np.concatenate(self.t), np.concatenate(self.env)

    def values(self, value, params) -> np.ndarray:
        count = sum(len(e) for e in self.env)
        size = vocab.bucket_length(count, minimum=64)  # padded: few distinct shapes to compile
        image, tokens, mask, c, h = (
            np.concatenate([*parts, np.zeros((size - count, *parts[0].shape[1:]), parts[0].dtype)])
            for parts in zip(*self.rows))
        tokens, mask = vocab.trim(tokens, mask)
        return np.asarray(value(params, (c, h), image, tokens, mask, np.zeros(size, bool)))[:count]


class RolloutCollector:
    """Collects `Rollout`s of ``num_steps`` x ``num_envs``; the live LSTM carry persists across them."""

    def __init__(self, vec: VecEnv, act, value, num_steps: int, recurrence: int, memory: int,
                 gamma: float, key, expert=None):
        """``expert`` (e.g. `bot_expert.BotExpert`): labels every step (``Rollout.expert_action``)
        and takes the actions of the episodes it drives."""
        self.vec, self.act, self.value = vec, act, value
        self.num_steps, self.recurrence, self.gamma = num_steps, recurrence, gamma
        n = vec.num_envs
        self.obs = vec.reset()
        self.reset = np.ones(n, bool)
        self.carry = ResetLSTM.initial_carry(n, memory)
        self.key = key
        self.stats = EpisodeStats()
        self._greedy = jnp.asarray(False)
        self.expert = expert
        self.taken = np.zeros(n, np.int32)  # the previous step's actions, for the expert

    def collect(self, params) -> Rollout:
        t_max, n = self.num_steps, self.vec.num_envs
        image = np.zeros((t_max, *self.obs.image.shape), np.uint8)
        goal_index = np.zeros((t_max, n), np.int32)
        reset = np.zeros((t_max, n), bool)
        action = np.zeros((t_max, n), np.int32)
        log_prob = np.zeros((t_max, n), np.float32)
        value = np.zeros((t_max, n), np.float32)
        reward = np.zeros((t_max, n), np.float32)
        done = np.zeros((t_max, n), np.float32)
        expert_action = np.full((t_max, n), -1, np.int32)
        chunk_carries = []
        table: dict[str, int] = {}  # mission -> row of the goal table
        table_rows = []
        rows_now = np.zeros(n, np.int32)  # each env's row; missions change only at episode starts
        cut = _TimeLimitEnds()  # episodes ended by the time limit: valued in one batch at the end

        for t in range(t_max):
            if t % self.recurrence == 0:
                chunk_carries.append(self.carry)
            obs = self.obs
            for i in range(n) if t == 0 else np.flatnonzero(self.reset):
                mission = self.vec.missions[i]
                if mission not in table:
                    table[mission] = len(table_rows)
                    table_rows.append((obs.tokens[i], obs.mask[i]))
                rows_now[i] = table[mission]
            goal_index[t] = rows_now
            tokens, mask = vocab.trim(obs.tokens, obs.mask)
            if self.expert is not None:  # before acting: the bot reads the state the agent acts on
                expert_action[t] = self.expert.advise(self.reset, self.taken)
            a, logp, v, carry, self.key = self.act(
                params, self.carry, obs.image, tokens, mask, self.reset, self.key, self._greedy
            )
            a, logp, v = jax.device_get((a, logp, v))
            if self.expert is not None:  # log_prob stays the learner's: imitation does not use it
                a = np.where(self.expert.drives & (expert_action[t] >= 0), expert_action[t], a)
                self.taken = a
            step = self.vec.step(a)
            bootstrap = np.flatnonzero(step.truncated & ~step.terminated)
            if len(bootstrap):  # time limit: the episode goes on in principle, so bootstrap (below)
                cut.add(t, bootstrap, step.final_obs, carry)
            ended = step.terminated | step.truncated
            image[t], reset[t], action[t], log_prob[t], value[t] = obs.image, self.reset, a, logp, v
            reward[t], done[t] = step.reward, ended
            self._record_episodes(step)
            self.obs, self.reset, self.carry = step.obs, ended, carry

        if cut.t:
            reward[cut.index()] += self.gamma * cut.values(self.value, params)
        tokens, mask = vocab.trim(*map(np.stack, zip(*table_rows)))
        rows = vocab.bucket_length(len(table_rows), minimum=64)  # padded: few distinct shapes
        goal_tokens = np.zeros((rows, tokens.shape[1]), np.int32)
        goal_mask = np.zeros((rows, tokens.shape[1]), bool)
        goal_tokens[: len(tokens)], goal_mask[: len(tokens)] = tokens, mask
        o_tokens, o_mask = vocab.trim(self.obs.tokens, self.obs.mask)
        last_value = self.value(params, self.carry, self.obs.image, o_tokens, o_mask, self.reset)
        carry = jax.tree.map(lambda *c: jnp.stack(c), *chunk_carries)
        return Rollout(image, goal_index, reset, action, log_prob, value, reward, done, carry,
                       goal_tokens, goal_mask, last_value, None if self.expert is None else expert_action)

    def _record_episodes(self, step):
        for i in np.flatnonzero(step.terminated | step.truncated):
            self.stats.returns.append(float(step.episode_return[i]))
            self.stats.lengths.append(int(step.episode_length[i]))
            self.stats.successes.append(envs.success(step.reward[i], step.terminated[i]))
