"""Closed-loop evaluation (`eval/closed_loop.py`, `python -m dexroam_train.evaluate closed_loop`):
the Wilson interval, the runner on a tiny untrained policy, the zero and replay baselines, and
bad settings as one named error. Small: 48x64 views, 1-2 episodes of a few control steps."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dexroam_train.core import layout
from dexroam_train.eval import closed_loop as cl
from dexroam_train.eval.closed_loop_report import wilson_interval

# before any test of the session renders (see preload_triton): collection imports this module
cl.preload_triton()

SMALL = ["task=box_lift", "image_size=[48,64]", "device=cpu", "progress=false"]


@pytest.fixture(autouse=True)
def one_thread():
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def tiny_policy(deploy_kit) -> Path:
    """A tiny untrained GR00T-style checkpoint as training writes it (48x64 views, chunk 4)."""
    return deploy_kit.checkpoint("dexroam_groot")["run_dir"] / "checkpoints" / "last"


def run_cli(args: list[str]) -> int:
    from dexroam_train import evaluate

    return evaluate.main(["closed_loop", *args])


# ---------------------------------------------------------------------- Wilson interval
# Newcombe (1998), "Two-sided confidence intervals for the single proportion", Stat. Med. 17,
# Table I, method 3 (Wilson score, no continuity correction), and the ends at 0/n and n/n.
NEWCOMBE = [
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
]


@pytest.mark.parametrize("k, n, low, high", NEWCOMBE)
def test_wilson_interval_matches_published_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)


def test_wilson_interval_is_the_score_test_inversion():
    """Every p inside the interval passes the two-sided score test |k - np| <= z sqrt(np(1-p)),
    and points just outside fail it (the interval's definition, checked by brute force)."""
    z = 1.959963984540054
    for k, n in [(0, 1), (1, 1), (3, 7), (5, 10), (19, 20), (37, 50)]:
        lo, hi = wilson_interval(k, n)
        assert 0.0 <= lo <= k / n <= hi <= 1.0
        inside = np.linspace(lo, hi, 101)[1:-1]
        assert np.all(np.abs(k - n * inside) <= z * np.sqrt(n * inside * (1 - inside)))
        for p in (lo - 1e-4, hi + 1e-4):
            if 0.0 < p < 1.0:
                assert abs(k - n * p) > z * math.sqrt(n * p * (1 - p))
    assert wilson_interval(5, 10, confidence=0.99)[0] < wilson_interval(5, 10)[0]


@pytest.mark.parametrize("k, n", [(-1, 5), (6, 5), (0, 0), (1.5, 3)])
def test_wilson_interval_refuses_impossible_counts(k, n):
    with pytest.raises(ValueError, match="successes|trials"):
        wilson_interval(k, n)


# ---------------------------------------------------------------------- the zero baseline
@pytest.mark.parametrize("mode", ["relative", "absolute"])
def test_zero_baseline_holds_the_robot_still_where_zeros_would_not(mode):
    """ "Zero" is the hold action of the mode: absolute slots at the state, relative pose slots the
    identity, base 0. The robot stays put; the literal zero vector would drive it away."""
    from dexroam_train.sim import DexRoamSimEnv

    env = DexRoamSimEnv(task="box_lift", action_mode=mode, image_size=(48, 64), max_steps=10)
    actor = cl.ZeroActor(mode)
    obs, _ = env.reset(seed=3)
    start, base = env.exact_state().copy(), env.base_pose().copy()
    for _ in range(6):
        obs, *_ = env.step(actor.act(obs))
    assert np.abs(env.exact_state() - start).max() < 1e-3
    assert np.abs(env.base_pose() - base).max() < 1e-6
    env.reset(seed=3)
    for _ in range(6):
        env.step(np.zeros(layout.ACTION_DIM))
    assert np.abs(env.exact_state() - start).max() > 0.05
    env.close()


def test_zero_baseline_cli_reports_its_episodes(tmp_path):
    out = tmp_path / "zero"
    rc = run_cli(
        [*SMALL, "baseline=zero", "episodes=1", "max_steps=3", "videos=0", f"out_dir={out}"]
    )
    assert rc == 0
    summary = json.loads((out / "closed_loop.json").read_text())
    assert summary["actor"] == "zero" and summary["episodes"] == 1
    assert summary["successes"] == 0 and summary["milestone_rates"]["lifted"] == 0.0
    assert summary["per_episode"][0]["steps"] == 3 and summary["seeds"] == [0]
    assert summary["settings"]["action_mode"] == "relative"


# ---------------------------------------------------------------------- a tiny policy
def test_closed_loop_cli_on_a_tiny_checkpoint(tiny_policy, tmp_path):
    """Two seeded episodes of 4 steps, 2 actions per chunk: JSON, markdown, PNG and one MP4."""
    import av

    out = tmp_path / "policy"
    args = ["episodes=2", "seed=5", "max_steps=4", "n_action_steps=2", "videos=1"]
    rc = run_cli([*SMALL, f"checkpoint={tiny_policy}", *args, f"out_dir={out}"])
    assert rc == 0
    summary = json.loads((out / "closed_loop.json").read_text())
    k, n = summary["successes"], summary["episodes"]
    assert n == 2 and summary["seeds"] == [5, 6]
    assert summary["success_rate"] == k / n
    assert summary["success_ci95"] == pytest.approx(list(wilson_interval(k, n)))
    assert set(summary["milestone_rates"]) == {"reached", "grasped", "lifted", "held"}
    assert summary["settings"]["n_action_steps"] == 2
    assert summary["settings"]["chunks_predicted"] == 4  # 2 episodes x 4 steps / 2 per chunk
    assert summary["settings"]["action_mode"] == "absolute"  # the checkpoint's record
    assert summary["time_s"]["policy"] > 0
    assert "95% Wilson interval" in (out / "closed_loop.md").read_text()
    assert (out / "closed_loop.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    videos = sorted((out / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["episode_000_seed_5.mp4"]
    with av.open(str(videos[0])) as container:
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(frames) == 5  # the reset frame and one per step
    assert frames[0].shape == (240, 320, 3) and frames[0].std() > 5  # the overview, not blank
    assert summary["per_episode"][0]["video"] == str(videos[0])


def test_policy_episodes_are_reproducible(tiny_policy):
    """Same seed, same episodes: seeding happens before the policy is loaded, as lerobot-eval."""
    settings = cl.ClosedLoopSettings(
        checkpoint=str(tiny_policy),
        episodes=1,
        seed=2,
        max_steps=3,
        image_size=(48, 64),
        videos=0,
        device="cpu",
        progress=False,
    )
    runs = []
    for _ in range(2):
        actor = RecordingPolicyActor.load(settings)
        cl.evaluate(settings, actor=actor)
        runs.append(np.stack(actor.actions))
    assert runs[0].shape == (3, layout.ACTION_DIM)
    np.testing.assert_array_equal(runs[0], runs[1])


class RecordingPolicyActor(cl.PolicyActor):
    """The runner's policy actor, keeping every action it returns."""

    actions: list

    @classmethod
    def load(cls, settings: cl.ClosedLoopSettings) -> "RecordingPolicyActor":
        base = cl.make_actor(settings)
        actor = cls(base.policy, base.n_action_steps, base.prompt)
        actor.actions = []
        return actor

    def act(self, observation):
        action = super().act(observation)
        self.actions.append(np.array(action))
        return action


# ---------------------------------------------------------------------- the replay baseline
def test_replay_baseline_plays_the_recorded_actions_then_holds(make_dataset, tmp_path):
    from dexroam_train.eval.dataset_io import load_episodes

    root = make_dataset(tmp_path / "demo", ["robot"], length=5, fps=10)
    settings = cl.ClosedLoopSettings(
        baseline="replay",
        dataset=str(root),
        episodes=1,
        max_steps=7,
        image_size=(48, 64),
        videos=0,
        progress=False,
    )
    base = cl.make_actor(settings)
    actor = RecordingReplayActor(base.actions, base.action_mode, base.source)
    summary = cl.evaluate(settings, actor=actor)
    recorded = load_episodes(root)[0][0].action
    assert actor.action_mode == "relative"  # the dataset's recorded mode
    np.testing.assert_allclose(np.stack(actor.applied[:5]), recorded)
    assert summary.per_episode[0]["steps"] == 7
    assert summary.actor.startswith("replay")
    # after the demonstration: the hold action (base still, identity arm motions), not more of it
    held = actor.applied[5]
    assert np.allclose(held[layout.action_slice("base")], 0.0)
    assert np.allclose(held[layout.action_slice("arm_left")], [0, 0, 0, 1, 0, 0, 0, 1, 0])
    with pytest.raises(cl.ClosedLoopSettingError, match="control_hz"):
        cl.make_actor(cl.ClosedLoopSettings(**{**settings.__dict__, "control_hz": 20.0}))
    with pytest.raises(cl.ClosedLoopSettingError, match="replay_episode"):
        cl.make_actor(cl.ClosedLoopSettings(**{**settings.__dict__, "replay_episode": 3}))


class RecordingReplayActor(cl.ReplayActor):
    """The replay baseline, keeping every action it returns."""

    def reset(self) -> None:
        super().reset()
        self.applied = []

    def act(self, observation):
        action = super().act(observation)
        self.applied.append(np.array(action))
        return action


# ---------------------------------------------------------------------- bad settings
def wrong_width_bundle(deploy_kit, tmp_path: Path) -> Path:
    """A bundle whose policy config declares 60-D states and 57-D actions: how a bundle of
    another robot looks to the evaluator, which reads the widths from config.json before
    loading any weights."""
    bundle = shutil.copytree(deploy_kit.bundle("dexroam_groot"), tmp_path / "other_robot")
    cfg = json.loads((bundle / "config.json").read_text())
    cfg["input_features"][layout.STATE_KEY]["shape"] = [60]
    cfg["output_features"][layout.ACTION_KEY]["shape"] = [57]
    (bundle / "config.json").write_text(json.dumps(cfg))
    return bundle


@pytest.mark.parametrize(
    "args, setting, mentions",
    [
        (["baseline=zero", "task=fold_laundry"], "task", ["box_lift", "pick_place"]),
        (["baseline=zero", "episodes=0"], "episodes", ["> 0"]),
        (["baseline=zero", "episodes=-3"], "episodes", ["> 0"]),
        (["baseline=sometimes"], "baseline", ["zero", "replay"]),
        ([], "checkpoint", ["baseline"]),
        (["baseline=replay"], "dataset", []),
        (["baseline=zero", "video_view=ceiling"], "video_view", ["overview"]),
        (["baseline=zero", "scene_spread=2"], "scene_spread", ["[0, 1]"]),
        (["CHECKPOINT", "n_action_steps=9"], "n_action_steps", ["chunk_size=4"]),
        (["WRONG_WIDTH"], "checkpoint", ["[53]", "[56]", "[60]", "[57]", "config.json"]),
    ],
)
def test_bad_settings_are_one_named_error(
    args, setting, mentions, tiny_policy, deploy_kit, tmp_path, capsys
):
    swap = {
        "CHECKPOINT": lambda: f"checkpoint={tiny_policy}",
        "WRONG_WIDTH": lambda: f"checkpoint={wrong_width_bundle(deploy_kit, tmp_path)}",
    }
    args = [swap[a]() if a in swap else a for a in args]
    out = tmp_path / "never"
    assert run_cli([*SMALL, *args, f"out_dir={out}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {setting}:")
    assert len(err.strip().splitlines()) == 1
    assert all(m in err for m in mentions), err
    assert not out.exists()  # refused before anything was written
