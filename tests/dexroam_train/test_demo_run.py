"""The bundled demo, reduced: real generators, real converters, tiny GR00T-style policy with
Human Pretrain + Cotrain FT, validation, export."""

from __future__ import annotations

import json
import math
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from dexroam_train.demo import DemoSettings, run_demo


def test_demo_reduced_end_to_end(tmp_path, capsys):
    s = DemoSettings(
        out=tmp_path / "demo",
        robot_episodes=3,
        human_episodes=2,
        robot_duration_s=1.2,
        steps=3,
        batch_size=2,
        chunk_size=4,
        wandb="disabled",
        overrides=("validation.max_batches=1", "validation.batch_size=2", "train.progress=false"),
    )
    summary = run_demo(s)
    out = capsys.readouterr().out
    assert "dexroam-train demo" in out and summary["checkpoint"] in out and "bundle" in out

    robot = LeRobotDataset("demo/robot", root=summary["robot_dataset"], video_backend="pyav")
    human = LeRobotDataset("demo/human", root=summary["human_dataset"], video_backend="pyav")
    assert robot.meta.total_episodes == 3 and human.meta.total_episodes == 2
    sources = {
        json.loads(x)["source"]
        for x in (Path(summary["human_dataset"]) / "meta" / "dexroam_episodes.jsonl")
        .read_text()
        .splitlines()
    }
    assert sources == {"human"}
    assert summary["episodes"] == {"robot": 2, "human": 2, "val": 1}

    result = json.loads((Path(summary["train_dir"]) / "results.json").read_text())
    assert result["recipe"] == "pretrain_cotrain_ft" and result["policy"] == "dexroam_groot"
    assert result["stage1"]["reused"] is False and Path(result["stage1"]["cache"]).is_dir()
    assert all(math.isfinite(v) for v in summary["val"].values()) and len(summary["val"]) == 11

    bundle = Path(summary["bundle"])
    for f in ("model.safetensors", "config.json", "bundle.json", "action_layout.json", "README.md"):
        assert (bundle / f).is_file(), f
    assert (tmp_path / "demo" / "demo_summary.json").is_file()
