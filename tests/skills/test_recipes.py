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



def test_without_a_recipe_a_run_is_the_shipped_skill_s_configuration():
    """`train/skills.py --skill S` trains what skills/grid/S/config.json records, from scratch:
    every option but the seed, the run folder, the progress bar and the warm start."""
    import json

    from support import ROOT

    from jaxhrl.runs import config as run_config

    def flat(tree, prefix=""):
        for key, value in tree.items():
            yield from flat(value, f"{prefix}{key}.") if isinstance(value, dict) else [(prefix + key, value)]

    def options(cfg):
        return dict(flat(json.loads(json.dumps(dataclasses.asdict(cfg), default=str))))

    own = {"run_dir", "seed", "progress", "warm_start.run"}
    for skill in ("goto", "open", "pickup", "unlock"):
        cfg = options(cli.parse(SkillTrainConfig, recipes.expand(["--skill", skill, "--run-dir", "r"])))
        shipped = options(run_config.load(SkillTrainConfig, ROOT / "skills" / "grid" / skill))
        assert {k: v for k, v in cfg.items() if k not in own} == {k: v for k, v in shipped.items() if k not in own}


def test_the_paper_s_recipe_is_the_trainer_s_own_defaults_and_resume_takes_no_recipe():
    assert recipes.expand(["--recipe", "ppo-curriculum", "--skill", "goto"]) == ["--skill", "goto"]
    cfg = cli.parse(SkillTrainConfig, recipes.expand(["--recipe", "ppo-curriculum", "--skill", "goto",
                                                      "--run-dir", "r"]))
    assert (cfg.obs, cfg.view, cfg.env, cfg.algo, cfg.imitation.frames) == ("view", 11, None, "ppo", 0)
    assert recipes.expand(["--skill", "goto", "--run-dir", "r", "--resume"]) == [
        "--skill", "goto", "--run-dir", "r", "--resume"]
    assert recipes.expand(["--help"]) == ["--help"]


@pytest.mark.parametrize("argv,message", [(["--recipe", "nope", "--skill", "goto"], "one of shipped"),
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
