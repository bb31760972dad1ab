import dataclasses

import pytest

from jaxhrl.runs import cli
from jaxhrl.skills import recipes
from jaxhrl.skills.config import SkillTrainConfig


def test_recipe_flags_come_first_so_the_command_line_wins():
    argv = recipes.expand(["--skill", "pickup", "--recipe", "grid", "--frames", "1000", "--run-dir", "r"])
    assert "--recipe" not in argv and argv[-6:] == ["--skill", "pickup", "--frames", "1000", "--run-dir", "r"]
    cfg = cli.parse(SkillTrainConfig, argv)
    assert (cfg.obs, cfg.view, cfg.net.arch, cfg.net.memory, cfg.imitation.expert) == ("grid", 22, "grid", 0, "route")
    assert cfg.env == "JaxHRL-Pickup-3x3-N18-L1-Far-T128-v0" and cfg.frames == 1000
    assert cfg.imitation.demo_frames == 200_000 and cfg.imitation.frames == 200_000
    assert recipes.expand(["--recipe=grid", "--skill", "goto"])[:2] == ["--env", "JaxHRL-Goto-3x3-N18-L1-Far-T128-v0"]
    assert recipes.expand(["--skill", "goto"]) == ["--skill", "goto"]


@pytest.mark.parametrize("argv,message", [(["--recipe", "nope", "--skill", "goto"], "one of grid"),
                                          (["--recipe", "grid"], "needs --skill")])
def test_bad_recipes_are_usage_errors(argv, message):
    with pytest.raises(recipes.RecipeError, match=message):
        recipes.expand(argv)


def test_mixture_recipe_demonstrates_on_the_far_level_and_the_skill_s_midway_levels():
    cfg = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-mix", "--skill", "unlock", "--run-dir", "r"]))
    assert cfg.imitation.demo_envs == ("JaxHRL-Unlock-3x3-N18-L1-Far-T128-v0",
                                       "JaxHRL-Unlock-Midway-GoToImpUnlock-T128-v0")  # the only level with locks
    assert cfg.imitation.demo_frames == cfg.frames == 600_000 and cfg.imitation.demo_epochs == 2
    goto = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-mix", "--skill", "goto", "--run-dir", "r"]))
    assert len(goto.imitation.demo_envs) == 4 and goto.env == goto.imitation.demo_envs[0]


def test_anneal_recipe_repeats_the_mixture_with_a_decaying_rate():
    mix = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-mix", "--skill", "open", "--run-dir", "r"]))
    cfg = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-anneal", "--skill", "open", "--run-dir", "r"]))
    assert cfg.imitation.demo_lr_decay and not mix.imitation.demo_lr_decay and cfg.imitation.demo_epochs == 3
    assert dataclasses.replace(cfg.imitation, demo_epochs=2, demo_lr_decay=False) == mix.imitation


def test_dagger_recipe_adds_learner_driven_frames_to_the_mixture():
    mix = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-mix", "--skill", "pickup", "--run-dir", "r"]))
    cfg = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-dagger", "--skill", "pickup", "--run-dir", "r"]))
    assert cfg.imitation.dagger_frames == 300_000 and cfg.imitation.demo_lr_decay
    assert cfg.frames == cfg.imitation.frames == cfg.imitation.demo_frames + cfg.imitation.dagger_frames
    assert cfg.imitation.demo_envs == mix.imitation.demo_envs and cfg.imitation.demo_frames == mix.imitation.demo_frames


def test_more_recipe_is_the_mixture_on_a_fresh_set_twice_as_large():
    mix = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-mix", "--skill", "unlock", "--run-dir", "r"]))
    cfg = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "grid-more", "--skill", "unlock", "--run-dir", "r"]))
    assert cfg.seed == 2 != mix.seed  # another seed: demonstrations the grid-mix run never saw
    assert cfg.imitation.demo_frames == cfg.frames == 1_200_000 and cfg.imitation.demo_workers == 2
    assert cfg.imitation.demo_lr_decay and cfg.imitation.demo_envs == mix.imitation.demo_envs
