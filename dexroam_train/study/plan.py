"""What the study runs, as the project's own command lines (each printed, run as a subprocess).

Folders under the study's output directory R:

    demos/robot/       the scripted teleoperator's robot HDF5 files (sim.teleop)
    demos/human/       the simulated human's recorder captures (synthetic sim-human)
    datasets/robot     robot demos converted (source=dexroam_hdf5)
    datasets/human     human captures converted through every alignment stage (source=human_capture)
    datasets/human_no_temporal, datasets/human_no_hands   the ablations' conversions
    datasets/human_retargeted_absolute   the paper's "before alignment" stage (distribution)
    datasets/*_relative   a study on absolute actions: robot and human (and no-temporal human)
                       converted again with relative ones, the paper's aligned stage (distribution)
    distribution/      MMD / SWD / PCA of human vs robot actions, before and after alignment
    runs/<job>/        one training run per recipe, robot budget and seed (stage 1 in stage1/)
    eval/<job>/        its closed-loop evaluation
    eval/baseline_replay/   no policy: robot demo 0's actions replayed open loop in every scene
    report/            study.md, study.json, success_vs_budget.png
"""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from dexroam_train.cli import quoted_value
from dexroam_train.study.config import EMBODIMENTS, StudyConfig

CONTROL_HZ = 10  # the simulator's control rate = the datasets' fps


@dataclass(frozen=True)
class Job:
    """One training run and its closed-loop evaluation."""

    recipe: str
    budget: int
    seed: int
    ablation: str | None = None  # human data converted without one stage (cotrain)

    @property
    def name(self) -> str:
        what = self.recipe if self.ablation is None else f"{self.recipe}_{self.ablation}"
        return f"{what}_r{self.budget:03d}_s{self.seed}"

    @property
    def two_stage(self) -> bool:
        return self.recipe.startswith("pretrain")

    @property
    def uses_human(self) -> bool:
        return self.recipe != "robot_only"


def jobs(s: StudyConfig) -> list[Job]:
    """Every run, in the order they start: first one two-stage run per seed (each trains that
    seed's stage 1, which the others then reuse from the cache, so 2 workers keep busy), then
    seed by seed and budget by budget every recipe and, at `ablation_budget`, the ablations: a
    study stopped early has every recipe measured on its first seed and budget before any
    second one."""
    first_two_stage = []
    for seed in s.seeds:
        recipe = next((r for r in s.recipes if r.startswith("pretrain")), None)
        if recipe is not None:
            first_two_stage.append(Job(recipe, s.robot_budgets[0], seed))
    rest = []
    for seed in s.seeds:
        for budget in s.robot_budgets:
            rest += [Job(r, budget, seed) for r in s.recipes]
            if budget == s.ablation_budget:
                rest += [Job("cotrain", budget, seed, a) for a in s.ablations]
    return first_two_stage + [j for j in rest if j not in first_two_stage]


class Paths:
    def __init__(self, root: Path):
        self.root = root

    demos_robot = property(lambda self: self.root / "demos" / "robot")
    demos_human = property(lambda self: self.root / "demos" / "human")
    robot = property(lambda self: self.root / "datasets" / "robot")
    distribution = property(lambda self: self.root / "distribution")
    stage1 = property(lambda self: self.root / "stage1")
    report = property(lambda self: self.root / "report")
    logs = property(lambda self: self.root / "logs")

    def human(self, ablation: str | None = None) -> Path:
        return self.root / "datasets" / ("human" if ablation is None else f"human_{ablation}")

    def run(self, job: Job) -> Path:
        return self.root / "runs" / job.name

    def eval(self, job: Job) -> Path:
        return self.root / "eval" / job.name

    @property
    def replay(self) -> Path:
        return self.root / "eval" / "baseline_replay"

    def checkpoint(self, job: Job) -> Path:
        return self.run(job) / "checkpoints" / "last" / "pretrained_model"


def shown(command: list[str]) -> str:
    """The command as a user types it (the interpreter as `python`)."""
    return shlex.join(["python", *command[1:]])


def module(name: str, *args: str) -> list[str]:
    return [sys.executable, "-m", name, *args]


def robot_demos_command(s: StudyConfig, p: Paths) -> list[str]:
    h, w = s.image_size
    return module(
        "dexroam_train.sim.teleop",
        str(p.demos_robot),
        f"--task={s.task}",
        f"--episodes={s.robot_demos}",
        f"--seed={s.robot_demo_seed}",
        "--image-size",
        str(h),
        str(w),
        f"--scene-spread={s.scene_spread}",
        "--no-progress",
    )


def human_demos_command(s: StudyConfig, p: Paths) -> list[str]:
    h, w = s.image_size
    gap = [f"--{k.replace('_', '-')}={v}" for k, v in sorted(s.gap.items()) if v is not None]
    return module(
        "dexroam_train.synthetic",
        "sim-human",
        str(p.demos_human),
        f"--task={s.task}",
        f"--episodes={s.human_episodes}",
        f"--seed={s.human_demo_seed}",
        f"--view-size={w}x{h}",
        f"--scene-spread={s.scene_spread}",
        *gap,
        *([] if s.tracking_noise else ["--no-tracking-noise"]),
        "--no-progress",
    )


def has_relative_twins(s: StudyConfig) -> bool:
    """Whether the study converts relative-action twins for the distribution: it trains on
    absolute actions, and the paper's table compares the aligned stage in relative ones."""
    return s.action_mode != "relative"


def relative_copy(dataset: Path) -> Path:
    """Where a dataset's relative-action twin goes (a study on absolute actions)."""
    return dataset.with_name(dataset.name + "_relative")


def convert_robot_command(
    s: StudyConfig, p: Paths, language: str, relative: bool = False
) -> list[str]:
    """The robot demos converted for training (`relative`: again with relative actions, for the
    distribution of a study on absolute ones)."""
    h, w = s.image_size
    return module(
        "dexroam_train.convert",
        "source=dexroam_hdf5",
        f"input={p.demos_robot}",
        f"output={relative_copy(p.robot) if relative else p.robot}",
        f"task={quoted_value(language)}",
        f"fps={CONTROL_HZ}",
        f"resize=[{h},{w}]",
        f"action_mode={'relative' if relative else s.action_mode}",
        "progress=false",
    )


# what each human conversion leaves out, as converter overrides: the ablations, and the paper's
# "before alignment" stage of the distribution table (retargeted, absolute, not resampled)
STAGE0 = "retargeted_absolute"
ABLATION_OVERRIDES = {
    None: [],
    STAGE0: [f"stage={STAGE0}"],
    "no_temporal": ["source.reader.temporal.enabled=false"],
    # the hands stage off: the XHand joints stay at 0 (open), what the robot gets without
    # retargeting the human fingers onto its hand
    "no_hands": ["source.reader.stages=[embodiment,temporal,action_semantic]"],
}


def convert_human_command(
    s: StudyConfig, p: Paths, ablation: str | None = None, relative: bool = False
) -> list[str]:
    h, w = s.image_size
    mode = "absolute" if ablation == STAGE0 else ("relative" if relative else s.action_mode)
    return module(
        "dexroam_train.convert",
        "source=human_capture",
        f"input={p.demos_human}",
        f"output={relative_copy(p.human(ablation)) if relative else p.human(ablation)}",
        f"source.reader.task_map={p.demos_human / 'tasks.yaml'}",
        f"source.reader.temporal.robot_dataset={p.robot}",
        "source.reader.crop_size=null",  # the simulated views are already the robot's 4:3
        f"source.reader.image_size=[{w},{h}]",
        f"fps={CONTROL_HZ}",
        f"action_mode={mode}",
        *ABLATION_OVERRIDES[ablation],
        "progress=false",
    )


def human_conversions(s: StudyConfig) -> list[str | None]:
    """The human datasets the study converts: all stages, each ablation, the stage-0 one."""
    return [None, *s.ablations, STAGE0]


def relative_conversions(s: StudyConfig) -> list[str | None]:
    """The human datasets converted again with relative actions: the paper's distribution table
    compares its aligned stage in relative actions, whatever the study trains on."""
    if not has_relative_twins(s):
        return []
    return [None, *(["no_temporal"] if "no_temporal" in s.ablations else [])]


def distribution_command(s: StudyConfig, p: Paths) -> list[str]:
    twin = relative_copy if has_relative_twins(s) else (lambda path: path)
    raw = twin(p.human("no_temporal"))
    return module(
        "dexroam_train.evaluate",
        "distribution",
        f"human={twin(p.human())}",
        f"robot={twin(p.robot)}",
        f"human_stage0={p.human(STAGE0)}",  # robot stage 0: absolute actions from its states
        *([f"human_raw_relative={raw}"] if "no_temporal" in s.ablations else []),
        f"out_dir={p.distribution}",
    )


def train_command(s: StudyConfig, p: Paths, job: Job) -> list[str]:
    human = [str(p.human(job.ablation))] if job.uses_human else []
    groot = s.policy.startswith("groot")
    vision = ["policy.tune_visual=true", "policy.tune_llm=true"] if s.tune_vision else []
    robot_id, human_id = EMBODIMENTS[s.embodiment]
    embodiment = [f"policy.embodiment_of_source=[{robot_id},{human_id}]"]
    return module(
        "dexroam_train",
        f"policy={s.policy}",
        f"recipe={job.recipe}",
        f"data.robot.roots=[{p.robot}]",
        f"data.human.roots=[{','.join(human)}]",
        f"data.robot.num_episodes={job.budget}",
        f"data.robot.num_val_episodes={s.num_val_episodes}",
        f"data.item_cache_mb={s.item_cache_mb}",
        f"policy.chunk_size={s.chunk_size}",
        f"policy.n_action_steps={s.n_action_steps}",
        *(vision + embodiment if groot else []),
        f"train.steps={s.steps}",
        f"pretrain.steps={s.pretrain_steps}",
        f"train.batch_size={s.batch_size}",
        f"optimizer.lr={s.lr}",
        f"train.save_every={s.steps}",
        "train.progress=false",
        f"validation.every={s.steps}",
        f"pretrain.cache_dir={p.stage1}",
        f"seed={job.seed}",
        f"device={s.device}",
        f"output_dir={p.run(job)}",
    )


def rollout_scenes(s: StudyConfig) -> list[str]:
    """The closed-loop evaluation's scenes and views: every checkpoint and the replay reference
    roll out in the same ones."""
    h, w = s.image_size
    return [
        f"task={s.task}",
        f"episodes={s.eval_episodes}",
        f"seed={s.eval_seed}",
        f"image_size=[{h},{w}]",
        f"scene_spread={s.scene_spread}",
        *([f"max_steps={s.eval_max_steps}"] if s.eval_max_steps else []),
    ]


def replay_command(s: StudyConfig, p: Paths) -> list[str]:
    """The reference without a policy: one robot demo's actions replayed open loop in each of the
    evaluation's scenes (what a policy that ignores its cameras could reach)."""
    return module(
        "dexroam_train.evaluate",
        "closed_loop",
        "baseline=replay",
        f"dataset={p.robot}",
        "replay_episode=0",
        *rollout_scenes(s),
        "videos=0",
        "progress=false",
        f"out_dir={p.replay}",
    )


def eval_command(s: StudyConfig, p: Paths, job: Job) -> list[str]:
    return module(
        "dexroam_train.evaluate",
        "closed_loop",
        f"checkpoint={p.checkpoint(job)}",
        *rollout_scenes(s),
        f"videos={s.videos}",
        *([f"device={s.device}"] if s.device != "auto" else []),
        "progress=false",
        f"out_dir={p.eval(job)}",
    )
