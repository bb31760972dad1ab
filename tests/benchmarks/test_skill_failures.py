"""benchmarks/skill_failures.py's probes, and evaluate()'s per-episode probe rates."""

import pytest
from minigrid.core.world_object import Ball, Box

from jaxhrl.benchmarks import skill_failures
from jaxhrl.env import envs, grammar, levels


def _facing(pick):
    """A one-room pickup level with ``pick(goal, env)``'s object moved into the cell the agent faces."""
    env = envs.make_env(levels.SCENES["pickup"][0][0].env_id)  # one room, the goal alone
    for seed in range(20):
        envs.quiet_reset(env, seed)
        if env.unwrapped.grid.get(*env.unwrapped.front_pos) is None:
            break
    u = env.unwrapped
    obj = pick(grammar.CHOICES[grammar.parse(env.mission)], u)
    if obj.cur_pos is not None:
        u.grid.set(*obj.cur_pos, None)
    u.grid.set(*u.front_pos, obj)
    return env


def _goal_object(goal, u):
    return next(o for o in u.grid.grid if o is not None and (o.type, o.color) == (goal.type, goal.color))


def _another_object(goal, u):
    return Box("grey") if (goal.type, goal.color) != ("box", "grey") else Ball("grey")


def test_probes_tell_the_goal_from_another_object():
    goal_env, other = _facing(_goal_object), _facing(_another_object)
    actions = goal_env.unwrapped.actions
    assert skill_failures.faced_goal(goal_env, actions.pickup)
    assert not skill_failures.picked_up_another(goal_env, actions.pickup)
    assert not skill_failures.faced_goal(other, actions.pickup)
    assert skill_failures.picked_up_another(other, actions.pickup)
    assert not skill_failures.picked_up_another(other, actions.forward)


def test_evaluate_reports_the_fraction_of_episodes_a_probe_held():
    import jax
    import optax

    from jaxhrl.nets.actor_critic import ActorCritic, NetworkConfig
    from jaxhrl.rl import agent
    from jaxhrl.skills.evaluation import evaluate

    net_cfg = NetworkConfig(conv=(4, 8, 8), memory=16, goal=16)
    network = ActorCritic(net_cfg)
    params = agent.init_train_state(network, optax.adam(1e-3), (7, 7), jax.random.key(0)).params
    act = agent.make_act(network)  # untrained: the probes' bookkeeping is what is tested
    env_id = levels.SCENES["pickup"][0][0].env_id
    out = evaluate(act, params, env_id, 6, net_cfg.memory, 7,
                   probes={"always": lambda env, a: True, "never": lambda env, a: False,
                           "first_step": lambda env, a: env.unwrapped.step_count == 0})
    assert out["always"] == 1.0 and out["never"] == 0.0 and out["first_step"] == 1.0


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        skill_failures.main(["--run-dir", str(tmp_path / "none")])
    assert exit_.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1


def test_unlock_probes_look_for_the_key_of_its_door():
    from minigrid.core.world_object import Key

    env = _facing(_another_object)  # a grey box (or ball) in front of the agent
    u = env.unwrapped
    u.mission = "unlock the red door"
    actions = u.actions
    assert skill_failures.picked_up_another(env, actions.pickup)  # not the red key
    assert not skill_failures.held_its_key(env, actions.forward)
    u.grid.set(*u.front_pos, Key("red"))
    assert not skill_failures.picked_up_another(env, actions.pickup)  # the key the door needs
    u.carrying = Key("blue")
    assert not skill_failures.held_its_key(env, actions.forward)
    u.carrying = Key("red")
    assert skill_failures.held_its_key(env, actions.forward)
