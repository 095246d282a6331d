"""`python -m dexroam_train +experiment=sim_study` end to end at the smoke size, as a user starts
it: demonstrations generated, converted, trained, evaluated closed loop, the report written; the
same command continues (nothing runs twice); bad settings are one named error, exit code 2."""

from __future__ import annotations

import json
import re
import os
import subprocess
import sys

import pytest

from dexroam_train.study.plan import Job

ENV = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
# the smoke size, two recipes and one ablation: every kind of step, fewer of them
SMOKE = [
    "+experiment=sim_study",
    "study.size=smoke",
    "study.recipes=[robot_only,pretrain_cotrain_ft]",
    "study.ablations=[no_hands]",
]


def study(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dexroam_train", *args],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=cwd,
        timeout=1500,
    )


@pytest.fixture(scope="module")
def smoke_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    done = study(*SMOKE, f"output_dir={root}", cwd=root)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return root, done


def test_the_study_runs_end_to_end_and_writes_its_report(smoke_study):
    root, done = smoke_study
    report = root / "report"
    assert f"study written to {root}" in done.stdout
    md = (report / "study.md").read_text()
    data = json.loads((report / "study.json").read_text())
    assert (report / "success_vs_budget.png").stat().st_size > 10_000
    # one cell per recipe and budget, plus the ablation, each with its evaluated episodes
    cells = {(c["recipe"], c["budget"], c["ablation"]) for c in data["cells"]}
    assert cells == {
        ("robot_only", 1, None),
        ("pretrain_cotrain_ft", 1, None),
        ("cotrain", 1, "no_hands"),
    }
    assert all(c["episodes"] == 1 for c in data["cells"])
    for label in ("Robot-only", "Human Pretrain + Cotrain FT", "without hand retargeting"):
        assert label in md
    # the data went through the real commands: recorder captures, converted datasets, runs
    assert len(list((root / "demos" / "human").glob("episode*.h5"))) == 2
    # the smoke size trains on absolute actions: the distribution's relative twins exist too
    twins = ("robot_relative", "human_relative")
    for name in ("robot", "human", "human_no_hands", "human_retargeted_absolute", *twins):
        assert (root / "datasets" / name / "meta" / "info.json").exists()
    assert json.loads((root / "datasets" / "human" / "meta" / "dexroam.json").read_text())
    for job in (Job("robot_only", 1, 0), Job("pretrain_cotrain_ft", 1, 0)):
        assert (root / "eval" / job.name / "closed_loop.json").exists()
    # the no-policy reference: one robot demo replayed open loop in the same scenes
    assert (root / "eval" / "baseline_replay" / "closed_loop.json").exists()
    assert "Reference without a policy" in md and data["replay_baseline"]["episodes"] == 1
    # the distribution gap and the time split by phase are in the report
    assert "MMD" in md and (root / "distribution" / "distribution.json").exists()
    linked = re.findall(r"!\[[^\]]*\]\((\.\./distribution/[^)]+\.png)\)", md)
    assert "../distribution/pca_tasks.png" in linked  # the PCA, stage by stage
    assert all((report / link).resolve().is_file() for link in linked)
    phases = data["time"]
    assert set(phases) >= {"generation", "conversion", "distribution", "training", "evaluation"}
    assert all(row["cpu_seconds"] > 0 for row in phases.values())


def test_the_same_command_continues_without_running_anything_again(smoke_study):
    root, _ = smoke_study
    again = study(*SMOKE, f"output_dir={root}", cwd=root)
    assert again.returncode == 0, again.stderr[-3000:]
    steps = json.loads((root / "report" / "study.json").read_text())["steps"]
    assert steps and all(step["skipped"] for step in steps)


@pytest.mark.parametrize(
    "override, named",
    [
        # (every setting's check in-process: test_config.py; here: through the command line)
        ("study.recipes=[robot_only,cotrian]", "study.recipes"),
        ("study.gap.height=2.5", "study.gap.height"),
        ("policy=pi05_tiny", "policy=pi05_tiny"),  # the study sets the runs itself
    ],
)
def test_a_bad_setting_is_one_named_error(tmp_path, override, named):
    done = study("+experiment=sim_study", override, f"output_dir={tmp_path}", cwd=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    assert named in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "demos").exists()  # nothing ran


def test_a_typo_in_a_study_key_is_refused_by_name(tmp_path):
    done = study("+experiment=sim_study", "study.robot_budget=[5]", cwd=tmp_path)
    assert done.returncode == 2
    assert "study.robot_budgets" in done.stderr  # the nearest valid key
