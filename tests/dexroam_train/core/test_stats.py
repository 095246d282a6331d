"""Dataset stats are stats of the frames: exact quantiles over every frame (as openpi's norm
stats), written by the converter and recomputed by `python -m dexroam_train.core.stats ROOT`."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from dexroam_train.core import layout
from dexroam_train.core.stats import QUANTILES, frame_stats


def _frames(root, feature):
    df = pd.concat(pd.read_parquet(p) for p in sorted((root / "data").rglob("*.parquet")))
    return np.stack(df[feature].to_numpy())


def test_frame_stats_are_numpy_quantiles_of_the_frames():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((101, 5)) ** 3
    st = frame_stats(x)
    for name, q in QUANTILES.items():
        np.testing.assert_allclose(st[name], np.quantile(x, q, axis=0))
    np.testing.assert_allclose(st["std"], x.std(axis=0))
    assert st["count"].tolist() == [101]
    with pytest.raises(ValueError, match="N >= 1"):
        frame_stats(np.zeros((0, 3)))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, make_dataset):
    # two episodes whose frames differ: the mean of their quantiles is not a quantile of the union
    root = tmp_path_factory.mktemp("stats") / "ds"
    make_dataset(root, ["robot", "robot"], length=12)
    return root


def test_converter_writes_exact_frame_quantiles_and_says_so(dataset):
    stats = json.loads((dataset / "meta" / "stats.json").read_text())
    for feature in (layout.STATE_KEY, layout.ACTION_KEY):
        frames = _frames(dataset, feature)
        for name in ("q01", "q10", "q50", "q90", "q99"):
            np.testing.assert_allclose(
                stats[feature][name],
                np.quantile(frames, QUANTILES[name], axis=0),
                rtol=1e-6,
                atol=1e-7,
            )
        assert stats[feature]["count"] == [len(frames)]
    for key in layout.IMAGE_KEYS:  # LeRobot's own image stats are kept
        assert key in stats
    described = json.loads((dataset / "meta" / "dexroam.json").read_text())["stats"]
    assert "exact" in described["method"] and described["quantiles"]["q01"] == 0.01


def test_stats_cli_recomputes_after_lerobot_deletes_an_episode(dataset, tmp_path):
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = LeRobotDataset("local/stats", root=dataset, video_backend="pyav")
    edited = tmp_path / "edited"
    delete_episodes(src, [0], output_dir=edited, repo_id="local/stats_edited")
    (edited / "meta" / "dexroam.json").write_text((dataset / "meta" / "dexroam.json").read_text())
    run = subprocess.run(
        [sys.executable, "-m", "dexroam_train.core.stats", str(edited)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert "over" in run.stdout and str(edited) in run.stdout
    stats = json.loads((edited / "meta" / "stats.json").read_text())
    frames = _frames(edited, layout.ACTION_KEY)
    assert stats[layout.ACTION_KEY]["count"] == [len(frames)]
    np.testing.assert_allclose(
        stats[layout.ACTION_KEY]["q99"], np.quantile(frames, 0.99, axis=0), rtol=1e-6, atol=1e-7
    )


def test_stats_cli_on_a_directory_that_is_no_dataset(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "dexroam_train.core.stats", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2
    assert run.stderr.strip().startswith("error:") and "Traceback" not in run.stderr
