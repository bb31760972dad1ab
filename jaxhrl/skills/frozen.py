"""The four frozen skills as one batched policy: every env runs the skill of its current option.

The skills share one architecture, so their parameters are stacked on a leading axis and one
jitted call runs all four on the whole batch and keeps, per env, the output of its own skill.
That costs 4x the (small) skill FLOPs, but no per-env parameter gathers and one dispatch per host
step. The parameters are plain arrays passed in, never given to an optimiser: skills stay frozen.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.env import grammar, vocab
from jaxhrl.nets.actor_critic import ActorCritic, NetworkConfig, ResetLSTM

DEFAULT_SKILLS_DIR = pathlib.Path(__file__).resolve().parents[2] / "skills" / "grid"
GOAL_LEN = 8  # every grammar goal has at most 5 words
SKILL_OF_CHOICE = np.array([grammar.SKILLS.index(c.skill) for c in grammar.CHOICES], np.int32)


def _goal_table():
    rows = [vocab.tokenize(c.text, max_len=GOAL_LEN) for c in grammar.CHOICES]
    return np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows])


@dataclasses.dataclass(frozen=True)
class SkillSet:
    params: dict | tuple  # one architecture: stacked, a leading axis of 4 on every leaf (grammar.SKILLS
    # order); skills of different architectures: a tuple of their 4 parameter trees
    net: NetworkConfig  # the first skill's (every skill has its memory size: they share one carry)
    view: int
    obs: str  # "view" (the egocentric partial view), "full" or "grid" (the whole grid), as the skills trained
    act: callable  # (params, carry, image, choice, reset, key, greedy) -> (action, carry, key)
    temperature: float = 1.0  # of the sampled actions, already folded into params (`with_temperature`)

    def initial_carry(self, n: int):
        return ResetLSTM.initial_carry(n, self.net.memory)


def make_skill_act(network: ActorCritic):
    """Jitted ``act(stacked_params, carry, image [N,V,V,3], choice [N], reset [N], key, greedy)``."""
    goal_tokens, goal_mask = (jnp.asarray(a) for a in _goal_table())
    skill_of_choice = jnp.asarray(SKILL_OF_CHOICE)

    def act(params, carry, image, choice, reset, key, greedy):
        goal_index = choice[None].astype(jnp.int32)  # [1, N] rows of the 48-goal table

        def one_skill(p):
            return network.apply(p, carry, image[None], goal_tokens, goal_mask, goal_index, reset[None])

        carries, logits, _ = jax.vmap(one_skill)(params)  # [4, N, M], [4, 1, N, 7]
        return _own_skill(carries, logits, skill_of_choice[choice], key, greedy)

    return jax.jit(act)


def _own_skill(carries, logits, skill, key, greedy):
    """Per env, the carry and (sampled or greedy) action of its own skill out of all four's."""
    rows = jnp.arange(skill.shape[0])
    carry = jax.tree.map(lambda c: c[skill, rows], carries)
    logits = logits[skill, 0, rows]
    key, sample_key = jax.random.split(key)
    action = jnp.where(greedy, jnp.argmax(logits, -1), jax.random.categorical(sample_key, logits))
    return action.astype(jnp.int32), carry, key


def make_mixed_skill_act(networks):
    """`make_skill_act` for skills of different architectures (``networks`` in grammar.SKILLS
    order, all with one memory size): each network runs on the whole batch, as the vmap does."""
    goal_tokens, goal_mask = (jnp.asarray(a) for a in _goal_table())
    skill_of_choice = jnp.asarray(SKILL_OF_CHOICE)

    def act(params, carry, image, choice, reset, key, greedy):
        goal_index = choice[None].astype(jnp.int32)
        outs = [net.apply(p, carry, image[None], goal_tokens, goal_mask, goal_index, reset[None])
                for net, p in zip(networks, params)]
        carries = jax.tree.map(lambda *c: jnp.stack(c), *[o[0] for o in outs])
        return _own_skill(carries, jnp.stack([o[1] for o in outs]), skill_of_choice[choice], key, greedy)

    return jax.jit(act)


SET_FILE = "skills.json"  # a skill set's own settings, beside its four run folders


def set_temperature(skills_dir) -> float:
    """The temperature the skills of ``skills_dir`` act with: its skills.json's "temperature"
    (chosen by measurement for that set), else 1 (the trained policy as it is)."""
    path = pathlib.Path(skills_dir) / SET_FILE
    if not path.exists():
        return 1.0
    temperature = float(json.loads(path.read_text()).get("temperature", 1.0))
    if not (np.isfinite(temperature) and temperature > 0):  # 0 would divide the logits by zero
        raise ValueError(f"{path}: temperature must be a positive number, got {temperature}")
    return temperature


def with_temperature(params: dict, temperature: float) -> dict:
    """A policy's parameters with its action logits divided by ``temperature`` (the logits are
    the output of the ``actor_out`` layer, so scaling its weights and bias is exact): below 1,
    sampling keeps to the likeliest actions, where a memoryless policy's rare wrong moves (and
    a greedy one's loops) break episodes."""
    if temperature == 1.0:
        return params
    head = {k: v / temperature for k, v in params["params"]["actor_out"].items()}
    return {**params, "params": {**params["params"], "actor_out": head}}


def load_skills(skills_dir=DEFAULT_SKILLS_DIR, temperature: float | None = None) -> SkillSet:
    """Load ``<skills_dir>/{goto,open,pickup,unlock}`` (skill run folders): networks and
    parameters only, no optimiser. ``temperature``: of the skills' sampled actions; None: the
    set's own (`set_temperature`)."""
    from jaxhrl.runs.checkpoint import Checkpointer  # orbax: imported only when loading
    from jaxhrl.skills.config import network_config, read_config

    skills_dir = pathlib.Path(skills_dir)
    missing = [s for s in grammar.SKILLS if not (skills_dir / s / "config.json").exists()]
    if missing:
        raise FileNotFoundError(f"no skill run folder for {', '.join(missing)} under {str(skills_dir)!r}")
    configs = [read_config(skills_dir / s) for s in grammar.SKILLS]
    if len({(cfg.view, cfg.obs, cfg.net.memory) for cfg in configs}) != 1:
        raise ValueError("the four skills must share one view size, observation and memory size")
    temperature = set_temperature(skills_dir) if temperature is None else temperature
    params = []
    for skill in grammar.SKILLS:
        checkpointer = Checkpointer(skills_dir / skill / "checkpoints")
        params.append(with_temperature(checkpointer.restore_params(), temperature))
        checkpointer.close()
    nets = [network_config(cfg) for cfg in configs]
    view, obs = configs[0].view, configs[0].obs
    if len(set(nets)) > 1:
        params = tuple(jax.device_put(jax.tree.map(np.asarray, p)) for p in params)
        return SkillSet(params, nets[0], view, obs, make_mixed_skill_act([ActorCritic(n) for n in nets]), temperature)
    # numpy, then one transfer: an eager jnp.stack per leaf compiles a kernel per leaf shape.
    stacked = jax.device_put(jax.tree.map(lambda *leaves: np.stack([np.asarray(x) for x in leaves]), *params))
    return SkillSet(stacked, nets[0], view, obs, make_skill_act(ActorCritic(nets[0])), temperature)
