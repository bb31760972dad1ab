"""The four frozen skills as one batched policy: every env runs the skill of its current option.

Each host step groups the envs by the skill of their choice and runs each skill present on its
own envs only, one jitted call per skill (its batch padded to a power of two, so each network
compiles for a handful of batch sizes); one more jitted call samples every env's action from the
gathered logits. The whole-grid skills' route maps are relaxed before, in one call for the envs
of every skill together: the relaxation is elementwise, so each env's map is the same wherever
it is relaxed, and one loop over all envs costs less than one per skill (its steps, not its
width, are most of its cost). Running all four skills on the whole batch and keeping each env's own output
costs four times the FLOPs of the skills' forward passes, which are most of a planner run's time
(the whole-grid skills relax a route map 64 times per frame). The parameters are plain arrays
passed in, never given to an optimiser: skills stay frozen.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.env import grammar, vocab
from jaxhrl.nets.actor_critic import ActorCritic, NetworkConfig, ResetLSTM, encode_goals
from jaxhrl.nets.grid_encoder import cell_tables, route_costs
from jaxhrl.nets.route_planner import settle

DEFAULT_SKILLS_DIR = pathlib.Path(__file__).resolve().parents[2] / "skills" / "grid"
GOAL_LEN = 8  # every grammar goal has at most 5 words
SKILL_OF_CHOICE = np.array([grammar.SKILLS.index(c.skill) for c in grammar.CHOICES], np.int32)


def _goal_table():
    rows = [vocab.tokenize(c.text, max_len=GOAL_LEN) for c in grammar.CHOICES]
    return np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows])


@dataclasses.dataclass(frozen=True)
class SkillSet:
    params: tuple  # the four skills' parameter trees, in grammar.SKILLS order
    net: NetworkConfig  # the first skill's (every skill has its memory size: they share one carry)
    view: int
    obs: str  # "view" (the egocentric partial view), "full" or "grid" (the whole grid), as the skills trained
    act: callable  # (params, carry, image, choice, reset, key, greedy) -> (action, carry, key)
    temperature: float = 1.0  # of the sampled actions, already folded into params (`with_temperature`)

    def initial_carry(self, n: int):
        return ResetLSTM.initial_carry(n, self.net.memory)


def padded_size(n: int) -> int:
    """The batch a group of ``n`` envs runs in: the next power of two."""
    return 1 << (n - 1).bit_length()


def make_skill_act(networks, acting: bool = True):
    """``act(params, carry, image [N,V,V,3], choice [N], reset [N], key, greedy)`` for the skills'
    ``networks`` and parameter trees ``params`` (both in grammar.SKILLS order; networks may
    differ, memory sizes may not): a host function of a few jitted calls.

    ``acting`` (the default) computes the same actions as the networks' training-time forward
    pass with less work: each skill's 48 goal encodings, and for the whole-grid network the
    per-cell layers' outputs for every goal and cell content (`grid_encoder.cell_tables`), are
    computed once per parameter tree instead of on every call, the route planner stops relaxing
    once its map has settled (`settle`), the maps of all envs relax in one call whatever their
    skills (when the four share one route planner's shape), and
    every group's forward pass is dispatched before any result is read, so XLA can run them side
    by side. False: the training-time forward pass itself (the reference the tests compare with)."""
    goal_tokens, goal_mask = (jnp.asarray(a) for a in _goal_table())
    networks = [network.clone(acting=acting) for network in networks]

    def forward(network):
        memory = network.cfg.memory > 0
        grid = network.cfg.arch == "grid"

        def run(params, goals, carry, image, choice, reset, plan_dist):
            encodings, tables = (None, None) if goals is None else goals
            carry, logits, _ = network.apply(params, carry if memory else (), image[None], goal_tokens, goal_mask,
                                             choice[None].astype(jnp.int32), reset[None],
                                             None if encodings is None else encodings[choice][None], tables, plan_dist)
            return (carry if memory else ()), logits[0]

        def encode(params):
            encodings = encode_goals(network.cfg, params, goal_tokens, goal_mask)
            return encodings, cell_tables(network.cfg, params, encodings) if grid else None

        return jax.jit(run), jax.jit(encode)

    compiled = {}  # one jitted forward per architecture: skills that share one share its compilations
    for network in networks:
        compiled.setdefault(network.cfg, forward(network))
    runs = [compiled[network.cfg][0] for network in networks]
    encoders = [compiled[network.cfg][1] for network in networks]
    goal_cache: dict[int, tuple] = {}  # id(params) -> (params, (goal encodings, cell tables) per skill, route costs)
    plan = {(n.cfg.arch, n.cfg.plan_steps, n.cfg.plan_channels, n.cfg.state_ids) for n in networks}
    shared_plan = acting and len(plan) == 1 and networks[0].cfg.arch == "grid" and networks[0].cfg.plan_steps > 0

    def goals_of(params):
        """(per skill its (goal encodings, cell tables), the route cost tables stacked over the skills)."""
        if not acting:
            return (None,) * len(params), None
        cached = goal_cache.get(id(params))
        if cached is None or cached[0] is not params:
            goals = tuple(encode(p) for encode, p in zip(encoders, params))
            costs = tuple(jnp.stack([g[1][k] for g in goals]) for k in (1, 2)) if shared_plan else None
            cached = goal_cache[id(params)] = (params, goals, costs)
        return cached[1], cached[2]

    @jax.jit
    def settle_all(end, enter, image, skill, choice):
        """Every env's route map, from its own skill's cost tables ([K, 48, N, C]), relaxed at once."""
        cfg = networks[0].cfg
        return settle(*route_costs(end, enter, image, (skill, choice), cfg.state_ids), cfg.plan_steps)

    @jax.jit
    def sample(logits, key, greedy):
        key, sample_key = jax.random.split(key)
        action = jnp.where(greedy, jnp.argmax(logits, -1), jax.random.categorical(sample_key, logits))
        return action.astype(jnp.int32), key

    memory = networks[0].cfg.memory > 0

    def act(params, carry, image, choice, reset, key, greedy):
        choice, reset, image = np.asarray(choice), np.asarray(reset), np.asarray(image)
        skill = SKILL_OF_CHOICE[choice]
        goals, costs = goals_of(params)
        # Host copies: each group reads its rows (padded as below) of the maps.
        dist = None if costs is None else np.asarray(settle_all(*costs, image, skill, choice))
        if memory:
            carry = jax.tree.map(np.array, carry)  # host copies, written row by row below
        launched = []
        for s in np.unique(skill):
            rows = np.flatnonzero(skill == s)
            # Padding repeats the group's first env; its extra outputs are dropped.
            padded = np.concatenate([rows, np.full(padded_size(len(rows)) - len(rows), rows[0])])
            group_carry = jax.tree.map(lambda c: c[padded], carry) if memory else ()
            launched.append((rows, runs[s](params[s], goals[s], group_carry, image[padded], choice[padded],
                                           reset[padded], None if dist is None else dist[padded])))
        logits = np.zeros((len(choice), 7), np.float32)
        for rows, (new_carry, group_logits) in launched:
            logits[rows] = np.asarray(group_logits)[: len(rows)]
            if memory:
                for leaf, new in zip(jax.tree.leaves(carry), jax.tree.leaves(new_carry)):
                    leaf[rows] = np.asarray(new)[: len(rows)]
        action, key = sample(logits, key, greedy)
        return action, carry, key

    return act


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
    params = tuple(jax.device_put(jax.tree.map(np.asarray, p)) for p in params)
    nets = [network_config(cfg) for cfg in configs]
    networks = [ActorCritic(n) for n in nets]
    return SkillSet(params, nets[0], configs[0].view, configs[0].obs, make_skill_act(networks), temperature)
