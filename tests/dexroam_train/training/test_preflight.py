"""The trainer checks its settings and data before building anything: bad datasets (a stock
LeRobot 14-D dataset, other image sizes, other fps) and bad settings end in exit code 2 with one
message naming each problem, without a traceback and without training."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dexroam_train.core import layout

COMMON = [
    "policy=pi05_tiny",
    "policy.chunk_size=4",
    "train.batch_size=2",
    "train.steps=2",
    "validation.every=0",
    "train.progress=false",
    "wandb.mode=disabled",
    "data.robot.num_val_episodes=1",
]


@pytest.fixture(scope="module")
def roots(tmp_path_factory, make_dataset) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("preflight")
    return {
        "robot": make_dataset(base / "robot", ["robot"] * 3, length=6, seed=1),  # 64x48 at 30 fps
        "human_vga": make_dataset(
            base / "human_vga", ["human"] * 1, length=4, height=480, width=640, seed=2
        ),
        "human_15fps": make_dataset(base / "human_15fps", ["human"] * 1, length=4, fps=15, seed=3),
        "stock_14d": stock_lerobot_dataset(base / "stock_14d", dim=14, fps=10),
    }


def stock_lerobot_dataset(
    root: Path, dim: int, fps: int, episodes: int = 1, length: int = 4
) -> Path:
    """A dataset written by LeRobot's own LeRobotDataset.create: `dim`-D state and action, one
    camera (not the project's stereo pair)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        layout.STATE_KEY: {"dtype": "float32", "shape": (dim,), "names": None},
        layout.ACTION_KEY: {"dtype": "float32", "shape": (dim,), "names": None},
        "observation.images.top": {
            "dtype": "image",
            "shape": (48, 64, 3),
            "names": ["height", "width", "channels"],
        },
    }
    ds = LeRobotDataset.create(
        repo_id=f"test/{root.name}", fps=fps, features=features, root=root, use_videos=False
    )
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        for _ in range(length):
            ds.add_frame(
                {
                    layout.STATE_KEY: rng.normal(size=dim).astype(np.float32),
                    layout.ACTION_KEY: rng.normal(size=dim).astype(np.float32),
                    "observation.images.top": rng.integers(0, 255, (48, 64, 3), dtype=np.uint8),
                    "task": "fold the towel",
                }
            )
        ds.save_episode()
    ds.finalize()
    return root


def train_cli(tmp_path: Path, *overrides: str) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        "-m",
        "dexroam_train",
        *COMMON,
        f"hydra.run.dir={tmp_path / 'run'}",
        f"pretrain.cache_dir={tmp_path / 'cache'}",
        *overrides,
    ]
    return subprocess.run(
        cmd,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )


def assert_refused(proc: subprocess.CompletedProcess, tmp_path: Path) -> str:
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out[-3000:]
    assert "Traceback" not in out, out[-3000:]
    assert out.count("problem(s) found before training") == 1, out[-3000:]  # one error
    assert not (tmp_path / "run" / "checkpoints").exists()  # nothing was trained
    return proc.stderr


def test_bad_datasets_are_all_reported_in_one_error(roots, tmp_path):
    robot, vga, slow, stock = (roots[k] for k in ("robot", "human_vga", "human_15fps", "stock_14d"))
    proc = train_cli(
        tmp_path,
        "recipe=cotrain",
        f"data.robot.roots=[{robot}]",
        f"data.human.roots=[{vga},{slow},{stock}]",
    )
    err = assert_refused(proc, tmp_path)
    lines = [line for line in err.splitlines() if line.startswith("  - ")]
    cam = layout.IMAGE_KEYS[0]

    def problem(root: Path, *parts: str) -> str:
        hits = [
            line
            for line in lines
            if line.startswith(f"  - {root}: ") and all(p in line for p in parts)
        ]
        assert len(hits) == 1, (root, parts, err)
        return hits[0]

    # the 14-D stock dataset: widths against the layout, its camera and its fps
    problem(stock, "observation.state", "expected shape (53,)", "found shape (14,)")
    problem(stock, "action", "expected shape (56,)", "found shape (14,)")
    problem(stock, "camera keys", cam, "observation.images.top")
    problem(stock, "fps", f"expected 30 (as in {robot})", "found 10")
    # 640x480 videos next to 64x48 ones, both views
    for key in layout.IMAGE_KEYS:
        problem(vga, f"{key} image size", "expected 64x48", "found 640x480")
    problem(slow, "fps", "expected 30", "found 15")
    assert len(lines) == 4 + 2 + 1, err  # nothing else, nothing twice
    assert not any(str(robot) + ":" in line for line in lines)


def test_budget_larger_than_the_data_is_named(roots, tmp_path):
    proc = train_cli(
        tmp_path,
        "recipe=robot_only",
        f"data.robot.roots=[{roots['robot']}]",
        "data.robot.num_episodes=5",
    )
    err = assert_refused(proc, tmp_path)
    assert (
        "data.robot.num_episodes: expected at most the 2 robot episodes left after 1 validation"
        in err
    )
    assert "found 5" in err


@pytest.mark.parametrize(
    "case, overrides, named",
    [
        ("negative steps", ["train.steps=-3"], "train.steps: expected an integer >= 1; found -3"),
        (
            "the policy's own check",
            ["policy.n_action_steps=64"],
            "policy: expected a valid policy config; found "
            "DexroamPi05Config.n_action_steps (64) > chunk_size (4)",
        ),
        (
            "stage-1 warmup with the policy's schedule",
            ["recipe=pretrain_ft", "scheduler=policy_preset", "pretrain.warmup_steps=3"],
            "pretrain.warmup_steps / pretrain.warmup_ratio: expected null with this scheduler",
        ),
        (
            "negative weight",
            ["recipe.stage2.robot=-1.0"],
            "recipe.stage2.robot: expected a sampling weight >= 0",
        ),
        (
            "robot and human",
            ["data.human.roots=[{robot}]"],
            "data.robot.roots and data.human.roots",
        ),
        (
            "all to validation",
            ["data.robot.num_val_episodes=3"],
            "data.robot.num_val_episodes: expected fewer than",
        ),
    ],
)
def test_bad_settings_exit_2_with_the_key_named(roots, tmp_path, case, overrides, named):
    overrides = [o.format(robot=roots["robot"]) for o in overrides]
    proc = train_cli(
        tmp_path, "recipe=robot_only", f"data.robot.roots=[{roots['robot']}]", *overrides
    )
    err = assert_refused(proc, tmp_path)
    assert named in err, err
    assert not (tmp_path / "run" / "results.json").exists()  # neither trained nor "not applicable"


@pytest.mark.parametrize(
    "override, named, nearest",
    [
        ("+train.stpes=3", "train.stpes", "train.steps"),
        ("+sed=3", "sed", "seed"),
        ("train.stpes=3", "train.stpes", "train.steps"),
        ("++validation.evrey=3", "validation.evrey", "validation.every"),
    ],
)
def test_unknown_keys_are_refused_appended_or_not(roots, tmp_path, override, named, nearest):
    """A typo never trains with the setting ignored: `+key=` included, exit 2, the key and the
    nearest valid full path named, nothing written."""
    proc = train_cli(
        tmp_path, "recipe=robot_only", f"data.robot.roots=[{roots['robot']}]", override
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert f"unknown key {named!r}" in proc.stderr and f"did you mean {nearest}=" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_settings_checked_together(roots, compose_train):
    """Several bad settings: each one named, in one list (no CLI: the config as composed)."""
    from dexroam_train.training.config import from_hydra
    from dexroam_train.training.preflight import PreflightError

    cfg = compose_train(
        [
            "train.steps=0",
            "scheduler.warmup_ratio=1.5",
            "optimizer.betas=[0.9,1.5]",
            "data.video_backend=ffmpeg",
            "recipe.stage2.robot=nan",
            f"data.robot.roots=[{roots['robot']}]",
            "output_dir=out",
            "pretrain.cache_dir=cache",
        ]
    )
    with pytest.raises(PreflightError) as info:
        from_hydra(cfg)
    keys = [p.feature for p in info.value.problems]
    assert keys == [
        "recipe.stage2.robot",
        "data.video_backend",
        "optimizer.betas",
        "scheduler.warmup_ratio",
        "train.steps",
    ]


@pytest.mark.parametrize(
    "override, named",
    [
        ("train.steps=abc", "full_key: train.steps"),  # the typed config: not an integer
        ("train.stpes=3", "'train.stpes'"),  # not a key of the schema
        ("optimizer.lr=fast", "full_key: optimizer.lr"),
    ],
)
def test_config_type_errors_exit_2_naming_the_key(roots, tmp_path, override, named):
    """Hydra refuses these while composing the typed config (before the trainer starts); the
    exit code is 2 as for every settings error, the key is named, no traceback."""
    proc = train_cli(
        tmp_path, "recipe=robot_only", f"data.robot.roots=[{roots['robot']}]", override
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out[-3000:]
    assert "Traceback" not in out and named in out, out[-3000:]
    assert not (tmp_path / "run").exists()


def test_action_mode_and_budgets_per_task(roots, tmp_path):
    """Datasets converted with other action modes are refused; per-task hold-out and budgets
    count within each task (no CLI: the checks on their own)."""
    import json
    import shutil

    from dexroam_train.training.preflight import check_datasets

    absolute = tmp_path / "absolute"
    shutil.copytree(roots["robot"], absolute)
    info = json.loads((absolute / "meta" / "dexroam.json").read_text())
    (absolute / "meta" / "dexroam.json").write_text(json.dumps({**info, "action_mode": "absolute"}))
    problems = check_datasets(
        {"robot": [roots["robot"], absolute]},
        num_val_episodes=1,
        weights={"stage2": {"robot": 1.0}},
    )
    assert [(p.where, p.feature, p.found) for p in problems] == [
        (str(absolute), "meta/dexroam.json action_mode", "'absolute'")
    ]
    # 3 robot episodes of one task: 1 held out per task leaves 2, a budget of 3 per task is too many
    problems = check_datasets(
        {"robot": [roots["robot"]]},
        budgets={"robot": 3},
        num_val_episodes=1,
        per_task=True,
        weights={"stage2": {"robot": 1.0}},
    )
    assert [p.feature for p in problems] == ["data.robot.num_episodes (task 'pick the can')"]
    assert (
        check_datasets(
            {"robot": [roots["robot"]]},
            budgets={"robot": 2},
            num_val_episodes=1,
            per_task=True,
            weights={"stage2": {"robot": 1.0}},
        )
        == []
    )
