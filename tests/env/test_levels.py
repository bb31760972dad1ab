import pytest
from minigrid.envs.babyai.core.verifier import GoToInstr, ObjDesc, OpenInstr, PickupInstr
from minigrid.utils.baby_ai_bot import BabyAIBot

from jaxhrl.env import envs, grammar, levels

ALL_SPECS = [spec for scenes in levels.SCENES.values() for scene in scenes for spec in scene]


@pytest.mark.parametrize("spec", ALL_SPECS, ids=lambda s: s.env_id)
def test_every_level_generates_missions_in_the_grammar(spec):
    env = envs.make_env(spec.env_id)
    side = spec.room_size - 1
    assert (env.width, env.height) == (spec.cols * side + 1, spec.rows * side + 1)
    for seed in range(3):
        envs.quiet_reset(env, seed)
        index = grammar.parse(env.mission)
        assert index is not None and grammar.CHOICES[index].skill == spec.skill, env.mission
        choice = grammar.CHOICES[index]
        objs = [o for o in env.grid.grid if o is not None and o.type == choice.type and o.color == choice.color]
        if spec.skill in ("goto", "pickup"):
            assert len(objs) == 1  # no distractor shares the goal: "the" is exact
        else:
            assert len(objs) == 1 and not objs[0].is_open  # the only door of its colour, closed
            assert objs[0].is_locked == (spec.skill == "unlock")
            if spec.skill == "unlock":
                assert any(o is not None and o.type == "key" and o.color == choice.color for o in env.grid.grid)


def _stock_instr(choice):
    """The BabyAI instruction with the same goal, for the bot (which plans from stock instrs)."""
    if choice.skill == "goto":
        return GoToInstr(ObjDesc(choice.type, choice.color))
    if choice.skill == "pickup":
        return PickupInstr(ObjDesc(choice.type, choice.color))
    return OpenInstr(ObjDesc("door", choice.color))  # the bot fetches the key of a locked door


@pytest.mark.parametrize("skill", grammar.SKILLS)
def test_the_bot_solves_the_hardest_level_and_success_is_the_verifier(skill):
    from jaxhrl.env.bot import BotTimeout, time_limit

    spec = levels.SCENES[skill][-1][-1]
    env = envs.make_env(spec.env_id)
    solved = 0
    # The bot can loop near locked doors: inside one replan() or as replans that never finish the
    # episode. The guard is one wall-clock budget per episode; such seeds are skipped.
    for seed in range(15):
        envs.quiet_reset(env, seed)
        mine = env.instrs
        env.instrs = _stock_instr(mine.choice)
        env.instrs.reset_verifier(env)
        bot = BabyAIBot(env)
        env.instrs = mine
        try:
            with time_limit(10.0):
                for _ in range(env.max_steps):
                    _, reward, terminated, truncated, _ = env.step(bot.replan())
                    if terminated or truncated:
                        break
        except BotTimeout:
            continue
        if truncated and not terminated:  # the far levels' 128 steps can be too few for the bot's detours
            continue
        assert terminated and envs.success(reward, terminated)
        assert reward == pytest.approx(1 - 0.9 * env.step_count / env.max_steps)
        solved += 1
        if solved == 5:
            return
    pytest.fail(f"the bot solved only {solved} of 15 seeds")


@pytest.mark.parametrize("skill", grammar.SKILLS)
def test_far_levels_pose_goals_as_the_planner_commands_them(skill):
    from jaxhrl.env.reachability import achievable_goals

    spec = levels.SCENES[skill][-1][-1]
    assert spec.far and spec.env_id.endswith("-Far-T128-v0")
    env = envs.make_env(spec.env_id)
    assert env.unwrapped.max_steps == 128
    other_room = 0
    for seed in range(20):
        envs.quiet_reset(env, seed)
        goal = grammar.parse(env.mission)
        assert goal in achievable_goals(env, skill)  # reachable without passing a locked door
        doors = [o for o in env.grid.grid if o is not None and o.type == "door"]
        assert not any(d.is_open for d in doors) and sum(d.is_locked for d in doors) == 1 + (skill == "unlock")
        choice = grammar.CHOICES[goal]
        target = next(o for o in env.grid.grid if o is not None and (o.type, o.color) == (choice.type, choice.color))
        agent_room = env.room_from_pos(*env.agent_pos)
        if skill in ("goto", "pickup"):
            other_room += env.room_from_pos(*target.cur_pos) is not agent_room
        else:
            other_room += not any(d is target for d in agent_room.doors)
    assert other_room >= 5  # the goal is usually behind closed doors


def _pickup_in_front(env, obj):
    """Puts ``obj`` in the cell the agent faces (cleared first) and picks it up."""
    u = env.unwrapped
    u.grid.set(*u.front_pos, obj)
    obj.cur_pos = tuple(u.front_pos)
    return env.step(u.actions.pickup)


@pytest.mark.parametrize("strict", [False, True])
def test_strict_pickup_levels_fail_a_wrong_pickup_at_once(strict):
    from minigrid.core.world_object import Ball, Box

    spec = levels.SCENES["pickup"][0][0]  # one room, the goal alone
    env = envs.make_env(levels.dataclasses.replace(spec, strict=strict).env_id)
    assert env.spec.id.endswith("-Strict-v0") == strict
    for seed in range(10):
        envs.quiet_reset(env, seed)
        if env.unwrapped.grid.get(*env.unwrapped.front_pos) is None:
            break
    goal = grammar.CHOICES[grammar.parse(env.mission)]
    wrong = Box(goal.color) if goal.type != "box" else Ball(goal.color)
    _, reward, terminated, _, _ = _pickup_in_front(env, wrong)
    assert env.unwrapped.carrying is wrong and reward == 0 and terminated == strict
    if strict:  # the right object still succeeds on a fresh episode
        envs.quiet_reset(env, seed)
        target = next(o for o in env.unwrapped.grid.grid
                      if o is not None and (o.type, o.color) == (goal.type, goal.color))
        env.unwrapped.grid.set(*target.cur_pos, None)
        _, reward, terminated, _, _ = _pickup_in_front(env, target)
        assert terminated and reward > 0


def test_strict_is_only_for_pickup():
    with pytest.raises(ValueError):
        levels.LevelSpec("goto", strict=True)


@pytest.mark.parametrize("skill", grammar.SKILLS)
def test_impunlock_levels_command_achievable_goals_in_the_test_levels_grid(skill):
    import gymnasium as gym
    from minigrid.envs.babyai.goto import GoToImpUnlock

    from jaxhrl.env.reachability import achievable_goals

    env = envs.make_env(levels.impunlock_env_id(skill))
    stock = gym.make("BabyAI-GoToImpUnlock-v0").unwrapped
    assert isinstance(env.unwrapped, GoToImpUnlock) and env.unwrapped.max_steps == 128
    assert (env.unwrapped.width, env.unwrapped.height) == (stock.width, stock.height)
    for seed in range(10):
        envs.quiet_reset(env, seed)
        goal = grammar.parse(env.mission)
        assert grammar.CHOICES[goal].skill == skill and goal in achievable_goals(env, skill)
        doors = [o for o in env.grid.grid if o is not None and o.type == "door"]
        assert sum(d.is_locked for d in doors) == 1 and not any(d.is_open for d in doors)
