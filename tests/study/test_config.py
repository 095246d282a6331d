"""The study's settings: presets, and a bad setting is one named error before anything runs."""

from __future__ import annotations

import dataclasses

import pytest

from dexroam_train.study import plan
from dexroam_train.study.config import ABLATIONS, RECIPES, SIZES, StudyConfig, StudySettingError


def test_presets_fill_only_what_is_left_null():
    s = StudyConfig(size="smoke", steps=7).resolved()
    assert s.steps == 7  # explicit wins
    assert s.robot_budgets == SIZES["smoke"]["robot_budgets"]
    assert s.eval_episodes == SIZES["smoke"]["eval_episodes"]
    default = StudyConfig().resolved()
    assert default.robot_demos == max(default.robot_budgets) + default.num_val_episodes
    # a preset per task: rollouts end at 1.5x the teleoperator's steps of that task
    assert default.eval_max_steps == 150
    assert StudyConfig(task="pick_place").resolved().eval_max_steps == 280
    assert StudyConfig(task="pick_place", eval_max_steps=300).resolved().eval_max_steps == 300


@pytest.mark.parametrize(
    "change, setting",
    [
        (dict(size="huge"), "study.size"),
        (dict(recipes=["robot_only", "cotrian"]), "study.recipes"),
        (dict(recipes=[]), "study.recipes"),
        (dict(ablations=["no_eyes"]), "study.ablations"),
        (dict(seeds=[]), "study.seeds"),
        (dict(seeds=[0, 0]), "study.seeds"),
        (dict(robot_budgets=[0, 5]), "study.robot_budgets"),
        (dict(ablation_budget=7), "study.ablation_budget"),
        (dict(eval_episodes=0), "study.eval_episodes"),
        (dict(task="stack_cups"), "study.task"),
        (dict(policy="act"), "study.policy"),
        (dict(action_mode="delta"), "study.action_mode"),
        (dict(n_action_steps=32), "study.n_action_steps"),
        (dict(robot_demo_seed=5), "study.robot_demo_seed"),  # overlaps the evaluation's scenes
        (dict(gap={"height": 2.5}), "study.gap.height"),
        (dict(gap={"speed": 0.1}), "study.gap.speed"),
        (dict(gap={"heigth": 1.8}), "study.gap.heigth"),
        (dict(scene_spread=1.2), "study.scene_spread"),
        (dict(item_cache_mb=-1), "study.item_cache_mb"),
        (dict(embodiment="human"), "study.embodiment"),
    ],
)
def test_a_bad_setting_is_one_named_error(change, setting):
    with pytest.raises(StudySettingError) as e:
        dataclasses.replace(StudyConfig(), **change).resolved()
    assert str(e.value).startswith(setting + ":"), str(e.value)


def test_null_gap_entries_keep_the_human_default():
    from dexroam_train.sim.human import HumanGap

    s = StudyConfig(gap={"height": None, "speed": 2.0})
    assert s.human_gap() == dataclasses.replace(HumanGap(), speed=2.0)


def test_jobs_cover_every_cell_and_train_each_stage_1_first():
    s = StudyConfig(size="default").resolved()
    jobs = plan.jobs(s)
    cells = {(j.recipe, j.budget, j.seed) for j in jobs if j.ablation is None}
    assert cells == {(r, b, k) for r in RECIPES for b in s.robot_budgets for k in s.seeds}
    ablations = {(j.ablation, j.seed) for j in jobs if j.ablation is not None}
    assert ablations == {(a, k) for a in ABLATIONS for k in s.seeds}
    assert len({j.name for j in jobs}) == len(jobs)
    # the first len(seeds) jobs are two-stage, one per seed: they train the shared stage 1s
    first = jobs[: len(s.seeds)]
    assert all(j.two_stage for j in first) and {j.seed for j in first} == set(s.seeds)


def test_commands_are_the_project_commands():
    s = StudyConfig(size="smoke").resolved()
    p = plan.Paths(__import__("pathlib").Path("/r"))
    job = plan.Job("cotrain", 1, 0, "no_hands")
    train = plan.shown(plan.train_command(s, p, job))
    assert train.startswith("python -m dexroam_train policy=groot_tiny recipe=cotrain")
    assert "data.human.roots=[/r/datasets/human_no_hands]" in train
    robot_only = plan.shown(plan.train_command(s, p, plan.Job("robot_only", 1, 0)))
    assert "data.human.roots=[]" in robot_only
    assert f"data.item_cache_mb={s.item_cache_mb}" in robot_only
    assert "policy.embodiment_of_source=[0,0]" in train  # DexRoam: both under one embodiment
    apart = dataclasses.replace(s, embodiment="per_source")
    assert "policy.embodiment_of_source=[0,1]" in plan.shown(plan.train_command(apart, p, job))
    spread = dataclasses.replace(s, scene_spread=0.4)
    for command in (
        plan.robot_demos_command(spread, p),
        plan.human_demos_command(spread, p),
    ):
        assert "--scene-spread=0.4" in command  # the same scenes for robot and human demos
    assert "scene_spread=0.4" in plan.eval_command(spread, p, job)  # ... and for the rollouts
    human = plan.shown(plan.convert_human_command(s, p, "no_temporal"))
    assert "source=human_capture" in human and "source.reader.temporal.enabled=false" in human
    assert "source.reader.temporal.robot_dataset=/r/datasets/robot" in human


@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_the_distribution_compares_relative_actions_whatever_the_policies_train_on(mode):
    s = dataclasses.replace(StudyConfig(size="smoke"), action_mode=mode).resolved()
    p = plan.Paths(__import__("pathlib").Path("/r"))
    dist = plan.distribution_command(s, p)
    twin = "_relative" if mode == "absolute" else ""
    assert f"robot=/r/datasets/robot{twin}" in dist and f"human=/r/datasets/human{twin}" in dist
    assert f"human_raw_relative=/r/datasets/human_no_temporal{twin}" in dist
    assert "human_stage0=/r/datasets/human_retargeted_absolute" in dist
    assert plan.relative_conversions(s) == ([] if mode == "relative" else [None, "no_temporal"])
    for command in (
        plan.convert_robot_command(s, p, "lift", relative=True),
        plan.convert_human_command(s, p, "no_temporal", relative=True),
    ):
        assert "action_mode=relative" in command and any(a.endswith("_relative") for a in command)
    # the training datasets keep the study's action mode
    assert f"action_mode={mode}" in plan.convert_robot_command(s, p, "lift")
    assert f"action_mode={mode}" in plan.convert_human_command(s, p)
