"""Report from hand-written results.json files: seed averaging, ordering, not-applicable cells."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from dexroam_train.report import main, make_report
from dexroam_train.eval.action_errors import METRICS


def _write(d: Path, recipe: str, robot: int, seed: int, value: float | None) -> None:
    d.mkdir(parents=True)
    r = {
        "recipe": recipe,
        "policy": "dexroam_groot",
        "budgets": {"robot": robot, "human": 50},
        "seed": seed,
        "episodes": {"robot": robot, "human": 50, "val": 2},
    }
    if value is None:
        r.update(status="not_applicable", reason="robot-only with 0 robot episodes")
    else:
        r.update(status="ok", val={m: value + i for i, m in enumerate(METRICS)})
    (d / "results.json").write_text(json.dumps(r))


def test_report_averages_seeds_and_marks_not_applicable(tmp_path):
    sweep = tmp_path / "sweep"
    _write(sweep / "0", "robot_only", 0, 0, None)
    _write(sweep / "1", "robot_only", 10, 0, 10.0)
    _write(sweep / "2", "robot_only", 10, 1, 20.0)  # second seed of the same setting
    _write(sweep / "3", "pretrain_cotrain_ft", 10, 0, 5.0)
    _write(sweep / "stage1_cache" / "x", "pretrain_cotrain_ft", 99, 0, 1.0)  # ignored
    paths = make_report(sweep)
    rows = list(csv.DictReader(paths["csv"].open()))
    assert [(r["recipe"], r["robot_episodes"], r["runs"]) for r in rows] == [
        ("robot_only", "0", "1"),
        ("robot_only", "10", "2"),
        ("pretrain_cotrain_ft", "10", "1"),
    ]
    assert rows[0][METRICS[0]] == "not applicable" and rows[0]["status"] == "not_applicable"
    assert float(rows[1][METRICS[0]]) == pytest.approx(15.0)
    assert float(rows[1][METRICS[3]]) == pytest.approx(18.0)
    md = paths["markdown"].read_text()
    # robot-only trains on no human episodes, whatever human data the sweep passed
    assert "| dexroam_groot | Robot-only | 0 | 0 | not applicable |" in md
    assert [r["human_episodes"] for r in rows] == ["0", "0", "50"]
    assert "| dexroam_groot | Human Pretrain + Cotrain FT | 10 | 50 | 5 |" in md
    assert paths["png"].read_bytes()[:4] == b"\x89PNG"


def test_report_cli_errors(tmp_path, capsys):
    assert main([f"sweep_dir={tmp_path / 'missing'}"]) == 2
    (tmp_path / "empty").mkdir()
    assert main([f"sweep_dir={tmp_path / 'empty'}"]) == 2
    assert "no results.json" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # a typo: refused with the nearest key, exit 2
        main([f"sweep_dir={tmp_path}", "+out_dri=x"])
    assert info.value.code == 2 and "did you mean out_dir=" in capsys.readouterr().err
    assert main([]) == 2 and "missing sweep_dir=" in capsys.readouterr().err
