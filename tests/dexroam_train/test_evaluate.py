import json
import subprocess
import sys

import numpy as np
import pytest

from dexroam_train import evaluate


@pytest.fixture(scope="module")
def datasets(tmp_path_factory, write_episodes, make_s1_episode):
    """One dataset with both sources (split by the sidecar's `source`), two tasks."""
    base = tmp_path_factory.mktemp("eval_cli")
    rng = np.random.default_rng(0)
    eps = []
    for task in ("pick_chips_can", "pour_water"):
        eps += [make_s1_episode(rng, 30, "human", task) for _ in range(2)]
        eps += [make_s1_episode(rng, 45, "robot", task, speed=0.6) for _ in range(2)]
    return {"mixed": write_episodes(base / "mixed", eps), "base": base}


def test_distribution_command(datasets, capsys):
    out = datasets["base"] / "dist"
    root = str(datasets["mixed"])
    rc = evaluate.main(["distribution", f"human={root}", f"robot={root}", f"out_dir={out}"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "| pick_chips_can |" in text and "| pour_water |" in text and "| all tasks |" in text
    assert "Average reduction over tasks: MMD" in text
    assert "retargeted-abs was DERIVED" in text  # no stage-0 datasets given: said so
    res = json.loads((out / "distribution.json").read_text())
    assert res["stage0_origin"] == "derived"
    rows = {r["task"]: r for r in res["rows"]}
    # per task: 2 x 30 human frames vs 2 x 45 robot frames -> balanced at 60 per source
    assert rows["pick_chips_can"]["aligned"]["n_per_source"] == 60
    assert rows["all tasks"]["stage0"]["n_per_source"] == 120
    for r in rows.values():
        assert r["aligned"]["mmd"] >= 0 and r["stage0"]["swd"] > 0
    assert len(res["figures"]) == 5 and all(
        (out / f).exists()
        for f in [
            "pca_pick_chips_can.png",
            "pca_pour_water.png",
            "pca_all_tasks.png",
            "pca_tasks.png",
            "mmd_swd_bars.png",
        ]
    )
    # explicit stage-0 roots take the same path
    rc = evaluate.main(
        [
            "distribution",
            f"human={root}",
            f"robot={root}",
            f"human_stage0={root}",
            f"robot_stage0={root}",
            f"human_raw_relative={root}",
            "per_task=false",
            f"out_dir={out}/explicit",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "Raw relative (no temporal resampling" in text and "DERIVED" not in text
    res2 = json.loads((out / "explicit" / "distribution.json").read_text())
    assert res2["stage0_origin"] == "given"
    raw = res2["rows"][0]["raw_relative"]
    assert raw["bandwidth"] == res2["rows"][0]["aligned"]["bandwidth"]
    # stage 0 read from the same (relative) datasets with seed 0 vs aligned with seed 1
    assert [r["task"] for r in res2["rows"]] == ["all tasks"]


def test_smoothness_and_replay_commands(datasets, capsys):
    root = str(datasets["mixed"])
    out = datasets["base"]
    assert evaluate.main(["smoothness", f"human={root}", f"robot={root}", f"out_dir={out}/sm"]) == 0
    text = capsys.readouterr().out
    assert "Retargeted Human" in text and "Teleoperated Robot" in text and "**Average**" in text
    sm = json.loads((out / "sm" / "smoothness.json").read_text())
    assert sm["pour_water"]["human"]["episodes_used"] == 2
    assert np.isfinite(sm["pour_water"]["robot"]["sparc"])

    assert (
        evaluate.main(
            ["replay", f"dataset={root}", "sources=[human]", "max_episodes=1", f"out_dir={out}/rp"]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "| Completed | | 1/1 | 1/1 | 2/2 |" in text
    rp = json.loads((out / "rp" / "replay.json").read_text())
    assert rp["all"]["ik_failures"] == 0 and rp["all"]["arm_left.position_mm_max"] < 1.0
    assert (
        evaluate.main(
            [
                "replay",
                f"dataset={root}",
                "sources=[robot]",
                "max_episodes=1",
                "targets=actions_closed_loop",
                f"out_dir={out}/rp2",
            ]
        )
        == 0
    )


def test_tcs_command_and_usage_errors(tmp_path, capsys):
    logs = tmp_path / "logs"
    logs.mkdir()
    for i, reached in enumerate([5, 3, 0]):
        (logs / f"t{i}.json").write_text(
            json.dumps({"task": "pick_chips_can", "strategy": "robot_only", "milestones": reached})
        )
    assert evaluate.main(["tcs", f"logs={logs}", f"out_dir={tmp_path}/out"]) == 0
    text = capsys.readouterr().out
    assert "| Pick Chips Can | - | robot_only | 3 | 0.33 ± 0.58 | 0.53 ± 0.50 |" in text
    assert (tmp_path / "out" / "tcs.png").exists() and (tmp_path / "out" / "tcs.csv").exists()
    assert evaluate.main(["distribution", "human=/nonexistent"]) == 2
    assert "missing required argument(s): robot=<...>" in capsys.readouterr().err
    assert evaluate.main(["distribution", "bogus=1"]) == 2
    assert "unknown key 'bogus'" in capsys.readouterr().err
    # appended or not, a typo is refused with the nearest valid key; the grammar is Hydra's
    assert evaluate.main(["offline", "+chekpoint=/x", "dataset=/y"]) == 2
    assert "unknown key 'chekpoint'" in (err := capsys.readouterr().err) and "checkpoint=" in err
    # --cfg job anywhere on the line prints the composed config
    assert evaluate.main(["offline", "stride=3", "--cfg", "job"]) == 0
    assert "stride: 3" in capsys.readouterr().out
    assert evaluate.main(["frobnicate"]) == 2
    assert (
        evaluate.main(
            ["distribution", f"human={tmp_path}", f"robot={tmp_path}", f"robot_stage0={tmp_path}"]
        )
        == 2
    )
    assert "robot_stage0 needs human_stage0" in capsys.readouterr().err
    assert evaluate.main(["smoothness", f"human={tmp_path}"]) == 2
    assert "not a LeRobot dataset (meta/info.json missing)" in capsys.readouterr().err


def test_module_entry_point_help():
    out = subprocess.run(
        [sys.executable, "-m", "dexroam_train.evaluate", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "distribution human=<root> robot=<root>" in out


def test_replay_names_the_sources_to_pass_and_evaluations_show_progress(
    datasets, tmp_path, capsys, write_episodes, make_s1_episode
):
    """The replay default (sources=[human]) on a robot-only dataset says which sources to pass;
    the longer evaluations draw a progress bar (on stderr)."""
    rng = np.random.default_rng(1)
    robot_only = write_episodes(
        tmp_path / "robot_only", [make_s1_episode(rng, 20, "robot", "pour_water") for _ in range(2)]
    )
    assert evaluate.main(["replay", f"dataset={robot_only}", f"out_dir={tmp_path}/rp"]) == 2
    err = capsys.readouterr().err
    assert "no episodes of sources=['human']" in err
    assert "the dataset has 2 robot episode(s): pass sources=[robot]" in err
    root = str(datasets["mixed"])
    assert evaluate.main(["smoothness", f"robot={root}", f"out_dir={tmp_path}/sm"]) == 0
    assert "smoothness (robot)" in capsys.readouterr().err
    assert (
        evaluate.main(
            [
                "distribution",
                f"human={root}",
                f"robot={root}",
                "per_task=false",
                f"out_dir={tmp_path}/dist",
            ]
        )
        == 0
    )
    assert "distribution (MMD, SWD, PCA)" in capsys.readouterr().err
