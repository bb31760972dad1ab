"""Host rollout loop: one jitted `act` call per step over a `VecEnv`, numpy buffers in between."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl import envs, vocab
from jaxhrl.agent import Rollout
from jaxhrl.networks import ResetLSTM
from jaxhrl.vecenv import VecEnv


def trim(tokens: np.ndarray, mask: np.ndarray):
    """Cut padding down to a bucketed length: the goal GRU then runs ~L_mission steps, not 64."""
    length = vocab.bucket_length(int(mask.sum(-1).max(initial=1)))
    return tokens[..., :length], mask[..., :length]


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
        time_limit_ends = []  # (t, envs, final obs, carry rows): their values are one batch at the end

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
            tokens, mask = trim(obs.tokens, obs.mask)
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
                final = step.final_obs
                time_limit_ends.append((t, bootstrap, final.image[bootstrap], final.tokens[bootstrap],
                                        final.mask[bootstrap], jax.tree.map(lambda c: np.asarray(c)[bootstrap], carry)))
            ended = step.terminated | step.truncated
            image[t], reset[t], action[t], log_prob[t], value[t] = obs.image, self.reset, a, logp, v
            reward[t], done[t] = step.reward, ended
            self._record_episodes(step)
            self.obs, self.reset, self.carry = step.obs, ended, carry

        if time_limit_ends:
            reward += self.gamma * self._final_values(params, time_limit_ends, reward.shape)
        tokens, mask = trim(*map(np.stack, zip(*table_rows)))
        rows = vocab.bucket_length(len(table_rows), minimum=64)  # padded: few distinct shapes
        goal_tokens = np.zeros((rows, tokens.shape[1]), np.int32)
        goal_mask = np.zeros((rows, tokens.shape[1]), bool)
        goal_tokens[: len(tokens)], goal_mask[: len(tokens)] = tokens, mask
        o_tokens, o_mask = trim(self.obs.tokens, self.obs.mask)
        last_value = self.value(params, self.carry, self.obs.image, o_tokens, o_mask, self.reset)
        carry = jax.tree.map(lambda *c: jnp.stack(c), *chunk_carries)
        return Rollout(image, goal_index, reset, action, log_prob, value, reward, done, carry,
                       goal_tokens, goal_mask, last_value, None if self.expert is None else expert_action)

    def _final_values(self, params, ends, shape) -> np.ndarray:
        """[T, N] values of the final observations of episodes cut by the time limit (0 elsewhere),
        in one call: one network call per such step was ~15% of a GoToObj rollout."""
        t_index = np.concatenate([np.full(len(envs_), t) for t, envs_, *_ in ends])
        env_index = np.concatenate([envs_ for _, envs_, *_ in ends])
        count = len(env_index)
        size = vocab.bucket_length(count, minimum=64)  # padded: few distinct shapes to compile

        def batch(k):
            rows = np.concatenate([end[k] for end in ends])
            return np.concatenate([rows, np.zeros((size - count, *rows.shape[1:]), rows.dtype)])

        carry = tuple(np.concatenate([c, np.zeros((size - count, c.shape[1]), c.dtype)])
                      for c in (np.concatenate(parts) for parts in zip(*(end[5] for end in ends))))
        tokens, mask = trim(batch(3), batch(4))
        v = np.asarray(self.value(params, carry, batch(2), tokens, mask, np.zeros(size, bool)))
        out = np.zeros(shape, np.float32)
        out[t_index, env_index] = v[:count]
        return out

    def _record_episodes(self, step):
        for i in np.flatnonzero(step.terminated | step.truncated):
            self.stats.returns.append(float(step.episode_return[i]))
            self.stats.lengths.append(int(step.episode_length[i]))
            self.stats.successes.append(envs.success(step.reward[i], step.terminated[i]))
