"""Closed-loop evaluation: a policy (or a baseline) drives `DexRoamSimEnv` for N seeded episodes.

    python -m dexroam_train.evaluate closed_loop checkpoint=<bundle | pretrained_model dir> \\
        task=box_lift episodes=20 seed=0 out_dir=outputs/eval/closed_loop

Episode i runs with seed `seed + i` (the scene's initial conditions), as stock `lerobot-eval
--seed=<seed>` seeds its episodes. The policy is loaded by `policies.runtime.load_policy` (the
code the servers run) and replans with a receding horizon: it predicts a chunk, the first
`n_action_steps` actions of it are executed (the policy config's `n_action_steps` unless set),
then it predicts again from the new observation. Its flow-matching noise comes from torch's
global generator, seeded once with `seed` before the policy is loaded, which is exactly what
`lerobot-eval` does (`set_seed(cfg.seed)`, then the policy): with the `dexroam_sim` plugin
(`sim/lerobot_env.py`) the two run the same episodes with the same actions.

An episode succeeds if the task's predicate held at any step (lerobot-eval's "any");
`terminate_on_success` ends it there. Milestones are latched in order (`sim.tasks`).

Baselines, by name (`baseline=`):
- `zero`: the "do nothing" action in the action space's own terms, not a vector of zeros. A
  zero in an absolute slot is a command to go to 0 (rot6d zeros are not even a rotation), so
  absolute slots get the current state's value (hands and head at their joints, and in
  absolute mode the arms and torso at their poses) and relative slots the identity (dT = I:
  zero translation, rot6d of I; base motion 0). The robot holds still.
- `replay`: one recorded demonstration's actions (an episode of a converted LeRobot dataset, in
  the dataset's recorded action mode) replayed open loop in every seed's scene, then `zero`.

Reported: success rate with its 95% Wilson interval, per-milestone rates, mean progress and
steps, per-episode records, where the time went; closed_loop.json / .md / .png and MP4 videos of
the first `videos` rollouts (`eval.closed_loop_report`).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dexroam_train.core import geometry as geo
from dexroam_train.core import layout
from dexroam_train.core.action_space import ACTION_MODES, ActionSpace
from dexroam_train.eval.closed_loop_report import (
    ClosedLoopSummary,
    EpisodeRecord,
    TimeBreakdown,
    VideoWriter,
    format_markdown,
    plot_summary,
    summarize,
    write_json,
)

BASELINES = ("zero", "replay")
VIDEO_VIEWS = ("overview", "head_left")
DEFAULT_IMAGE_SIZE = (96, 128)  # DexRoamSimEnv's default, for the baselines
OUTPUT_NAMES = ("closed_loop.json", "closed_loop.md", "closed_loop.png")


class ClosedLoopSettingError(ValueError):
    """A closed-loop setting with a value it cannot take; names the setting."""

    def __init__(self, setting: str, value: object, expected: str):
        self.setting = setting
        super().__init__(f"{setting}: {value!r} is not allowed; expected {expected}")


@dataclass(frozen=True)
class ClosedLoopSettings:
    """What one evaluation runs (conf/eval/closed_loop.yaml documents each field)."""

    task: str = "box_lift"
    episodes: int = 20
    seed: int = 0
    checkpoint: str | None = None
    baseline: str | None = None
    dataset: str | None = None
    replay_episode: int = 0
    n_action_steps: int | None = None
    image_size: tuple[int, int] | None = None
    control_hz: float = 10.0
    max_steps: int | None = None
    terminate_on_success: bool = True
    scene_spread: float = 1.0
    action_mode: str | None = None
    videos: int = 2
    video_view: str = "overview"
    device: str | None = None
    progress: bool = True

    @property
    def seeds(self) -> list[int]:
        return [self.seed + i for i in range(self.episodes)]


# ---------------------------------------------------------------------- checks
def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_settings(s: ClosedLoopSettings) -> ClosedLoopSettings:
    """Every setting checked before anything heavy is built; returns them normalized."""
    from dexroam_train.sim.errors import SimSettingError
    from dexroam_train.sim.tasks import TASKS, check_scene_spread

    if s.task not in TASKS:
        raise ClosedLoopSettingError("task", s.task, f"one of {sorted(TASKS)}")
    if not _is_int(s.episodes) or s.episodes <= 0:
        raise ClosedLoopSettingError("episodes", s.episodes, "an integer > 0")
    if not _is_int(s.seed) or s.seed < 0:
        raise ClosedLoopSettingError("seed", s.seed, "an integer >= 0")
    if (s.checkpoint is None) == (s.baseline is None):
        raise ClosedLoopSettingError(
            "checkpoint", s.checkpoint, f"a policy directory, or none with baseline={BASELINES}"
        )
    if s.baseline is not None and s.baseline not in BASELINES:
        raise ClosedLoopSettingError("baseline", s.baseline, f"one of {list(BASELINES)}")
    if s.baseline == "replay" and not s.dataset:
        raise ClosedLoopSettingError("dataset", s.dataset, "a converted dataset for replay")
    if s.action_mode is not None and s.action_mode not in ACTION_MODES:
        raise ClosedLoopSettingError("action_mode", s.action_mode, f"one of {ACTION_MODES}")
    if s.n_action_steps is not None and (not _is_int(s.n_action_steps) or s.n_action_steps < 1):
        raise ClosedLoopSettingError("n_action_steps", s.n_action_steps, "an integer >= 1")
    if not _is_int(s.videos) or s.videos < 0:
        raise ClosedLoopSettingError("videos", s.videos, "an integer >= 0")
    if s.video_view not in VIDEO_VIEWS:
        raise ClosedLoopSettingError("video_view", s.video_view, f"one of {list(VIDEO_VIEWS)}")
    try:
        check_scene_spread(s.scene_spread)
    except SimSettingError as e:
        raise ClosedLoopSettingError("scene_spread", s.scene_spread, e.expected) from None
    if s.max_steps is not None and (not _is_int(s.max_steps) or s.max_steps < 1):
        raise ClosedLoopSettingError("max_steps", s.max_steps, "an integer >= 1 or null")
    size = s.image_size
    if size is not None:
        ok = isinstance(size, (list, tuple)) and len(size) == 2
        if not ok or not all(_is_int(v) and v > 0 for v in size):
            raise ClosedLoopSettingError("image_size", size, "[height, width], both > 0")
        s = replace(s, image_size=(int(size[0]), int(size[1])))
    return s


def check_policy_widths(directory: Path) -> dict:
    """The policy config's state/action widths are the robot's 53/56 and it sees both head
    cameras; returns its config.json."""
    import json

    from dexroam_train.policies.bundle import CONFIG, BundleError
    from dexroam_train.policies.runtime import feature_shapes, policy_directory

    try:
        directory = policy_directory(directory)
    except BundleError as exc:
        raise ClosedLoopSettingError("checkpoint", str(directory), f"a policy directory ({exc})")
    cfg = json.loads((directory / CONFIG).read_text())
    inputs, outputs = feature_shapes(cfg, "input_features"), feature_shapes(cfg, "output_features")
    state, action = inputs.get(layout.STATE_KEY), outputs.get(layout.ACTION_KEY)
    if state != [layout.STATE_DIM] or action != [layout.ACTION_DIM]:
        raise ClosedLoopSettingError(
            "checkpoint",
            str(directory),
            f"a policy of this robot: input_features {layout.STATE_KEY!r} [{layout.STATE_DIM}] "
            f"and output_features {layout.ACTION_KEY!r} [{layout.ACTION_DIM}] in "
            f"{CONFIG}, got {state} and {action}",
        )
    missing = [k for k in layout.IMAGE_KEYS if k not in inputs]
    if missing:
        raise ClosedLoopSettingError(
            "checkpoint", str(directory), f"input_features with the head cameras, missing {missing}"
        )
    return cfg


# ---------------------------------------------------------------------- actors
class Actor(Protocol):
    """Who chooses the actions: `reset()` per episode, `act(observation)` -> (56,) per step."""

    name: str
    action_mode: str
    image_size: tuple[int, int] | None
    seconds: float  # time spent choosing actions (policy inference)

    def reset(self) -> None: ...

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray: ...


def hold_action(state: np.ndarray, space: ActionSpace) -> np.ndarray:
    """The action that keeps the robot where it is: absolute slots at the state's value,
    relative pose slots the identity dT, planar (base) motion zero."""
    parts = layout.split_state(np.asarray(state, dtype=np.float64))
    identity = geo.matrix_to_pose9(np.eye(4))
    action = {}
    for c in layout.ACTION_COMPONENTS:
        if c.kind == "planar":
            action[c.name] = np.zeros(c.dim)
        elif c.kind == "pose9" and space.is_relative(c.name):
            action[c.name] = identity
        else:
            action[c.name] = parts[c.name]
    return layout.join_action(action)


class ZeroActor:
    name = "zero"
    image_size = None

    def __init__(self, action_mode: str):
        self.space = ActionSpace.parse(action_mode)
        self.action_mode = self.space.mode
        self.seconds = 0.0

    def reset(self) -> None:
        pass

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return hold_action(observation[layout.STATE_KEY], self.space)


class ReplayActor:
    """One demonstration's recorded actions, open loop; then hold."""

    name = "replay"
    image_size = None

    def __init__(self, actions: np.ndarray, action_mode: str, source: str):
        self.actions = np.asarray(actions, dtype=np.float64)
        self.space = ActionSpace.parse(action_mode)
        self.action_mode = self.space.mode
        self.source = source
        self.seconds = 0.0
        self.t = 0

    def reset(self) -> None:
        self.t = 0

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        self.t += 1
        if self.t <= len(self.actions):
            return self.actions[self.t - 1]
        return hold_action(observation[layout.STATE_KEY], self.space)


class PolicyActor:
    """A loaded policy with a receding horizon: `n_action_steps` of each predicted chunk."""

    name = "policy"

    def __init__(self, policy: Any, n_action_steps: int, prompt: str):
        self.policy = policy
        self.n_action_steps = n_action_steps
        self.prompt = prompt
        self.action_mode = policy.action_mode
        shape = policy.meta.get("input_features", {}).get(layout.IMAGE_KEYS[0]) or []
        self.image_size = (int(shape[-2]), int(shape[-1])) if len(shape) == 3 else None
        self.seconds = 0.0
        self.chunks = 0
        self._queue: deque[np.ndarray] = deque()

    def reset(self) -> None:
        self._queue.clear()
        self.policy.reset()

    def act(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        if not self._queue:
            start = time.perf_counter()
            # no per-chunk seed: the noise continues torch's generator, as in lerobot-eval
            chunk = self.policy.predict_chunk({**observation, "task": self.prompt})
            self._queue.extend(chunk[: self.n_action_steps])
            self.seconds += time.perf_counter() - start
            self.chunks += 1
        return self._queue.popleft()


def policy_n_action_steps(policy_cfg: dict, requested: int | None) -> int:
    """The receding horizon: `requested`, else the policy config's n_action_steps; at most its
    chunk_size."""
    chunk = policy_cfg.get("chunk_size")
    steps = requested if requested is not None else policy_cfg.get("n_action_steps") or chunk
    if not _is_int(steps) or steps < 1 or (_is_int(chunk) and steps > chunk):
        raise ClosedLoopSettingError(
            "n_action_steps", steps, f"an integer in [1, chunk_size={chunk}]"
        )
    return int(steps)


def make_policy_actor(s: ClosedLoopSettings, prompt: str) -> PolicyActor:
    """Check the policy's widths, seed as lerobot-eval does, then load it."""
    from dexroam_train.policies.bundle import BundleError
    from dexroam_train.policies.runtime import load_policy

    cfg = check_policy_widths(Path(s.checkpoint))
    n_action_steps = policy_n_action_steps(cfg, s.n_action_steps)
    seed_everything(s.seed)
    try:
        policy = load_policy(s.checkpoint, device=s.device, action_mode=s.action_mode)
    except BundleError as exc:
        raise ClosedLoopSettingError("checkpoint", s.checkpoint, f"a loadable policy ({exc})")
    return PolicyActor(policy, n_action_steps, prompt)


def make_replay_actor(s: ClosedLoopSettings) -> ReplayActor:
    from dexroam_train.core.dataset_meta import DexroamDatasetMetadata
    from dexroam_train.eval.dataset_io import load_episodes

    episodes, fps = load_episodes(s.dataset, sources=None)
    by_index = {e.index: e for e in episodes}
    if s.replay_episode not in by_index:
        raise ClosedLoopSettingError(
            "replay_episode", s.replay_episode, f"an episode of {s.dataset}: {sorted(by_index)}"
        )
    if abs(float(fps) - float(s.control_hz)) > 1e-6:
        raise ClosedLoopSettingError(
            "control_hz", s.control_hz, f"the dataset's fps {fps} (its actions are per frame)"
        )
    mode = DexroamDatasetMetadata(s.dataset).action_space.mode
    if s.action_mode is not None and s.action_mode != mode:
        raise ClosedLoopSettingError("action_mode", s.action_mode, f"the dataset's {mode!r}")
    episode = by_index[s.replay_episode]
    return ReplayActor(episode.action, mode, episode.name)


def make_actor(s: ClosedLoopSettings) -> Actor:
    """The actor the settings name (the policy's widths checked before it is loaded)."""
    from dexroam_train.sim.tasks import TASKS

    if s.baseline == "zero":
        return ZeroActor(s.action_mode or "relative")
    if s.baseline == "replay":
        return make_replay_actor(s)
    return make_policy_actor(s, TASKS[s.task].language)


def seed_everything(seed: int) -> None:
    """LeRobot's own seeding (python, numpy, torch), the call lerobot-eval makes first."""
    from lerobot.utils.random_utils import set_seed

    set_seed(seed)


# ---------------------------------------------------------------------- rollouts
def preload_triton() -> None:
    """Import triton (if installed) before the simulator's first EGL render.

    Mesa's software EGL (llvmpipe) and triton each bring an LLVM; importing triton after an EGL
    context exists segfaults the process (measured: Mesa 22.3, triton 3.8, mujoco 4.2), and
    torch imports triton lazily (torch._dynamo, e.g. when a policy or the trainer loads after a
    rollout). Loaded first, both work."""
    import importlib.util

    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def make_env(s: ClosedLoopSettings, actor: Actor, render: bool) -> Any:
    from dexroam_train.sim import DexRoamSimEnv

    preload_triton()
    return DexRoamSimEnv(
        task=s.task,
        action_mode=actor.action_mode,
        image_size=s.image_size or actor.image_size or DEFAULT_IMAGE_SIZE,
        control_hz=float(s.control_hz),
        max_steps=s.max_steps,
        terminate_on_success=s.terminate_on_success,
        scene_spread=float(s.scene_spread),
        render_mode="rgb_array" if render else None,
    )


def wants_overview(s: ClosedLoopSettings, out_dir: Path | None) -> bool:
    """Whether the env must render the overview camera (videos of that view are written)."""
    return out_dir is not None and s.videos > 0 and s.video_view == "overview"


def _video_frame(env: Any, observation: dict, view: str) -> np.ndarray:
    return env.render() if view == "overview" else observation[layout.IMAGE_KEYS[0]]


def run_episode(
    env: Any,
    actor: Actor,
    index: int,
    seed: int,
    times: TimeBreakdown,
    video: Path | None = None,
    video_view: str = "overview",
) -> EpisodeRecord:
    """One rollout until the env truncates (or terminates on success)."""
    start = time.perf_counter()
    writer = VideoWriter(video, env.control_hz) if video is not None else None

    def record_frame(observation: dict) -> None:
        if writer is None:
            return
        t0 = time.perf_counter()
        frame = _video_frame(env, observation, video_view)
        t1 = time.perf_counter()
        writer.add(frame)
        times.video_render += t1 - t0
        times.video_write += time.perf_counter() - t1

    t0 = time.perf_counter()
    observation, info = env.reset(seed=seed)
    times.env_reset += time.perf_counter() - t0
    actor.reset()
    record_frame(observation)
    steps, first_success = 0, None
    while True:
        action = actor.act(observation)
        t0 = time.perf_counter()
        observation, _, terminated, truncated, info = env.step(action)
        times.env_step += time.perf_counter() - t0
        steps += 1
        if info["is_success"] and first_success is None:
            first_success = steps
        record_frame(observation)
        if terminated or truncated:
            break
    if writer is not None:
        t0 = time.perf_counter()
        writer.close()
        times.video_write += time.perf_counter() - t0
    return EpisodeRecord(
        index=index,
        seed=seed,
        success=first_success is not None,
        milestones=dict(info["milestones"]),
        progress=float(info["progress"]),
        steps=steps,
        first_success_step=first_success,
        seconds=time.perf_counter() - start,
        video=str(video) if video is not None else None,
    )


def evaluate(
    s: ClosedLoopSettings,
    out_dir: Path | None = None,
    actor: Actor | None = None,
    on_episode: Callable[[EpisodeRecord], None] | None = None,
    env: Any | None = None,
) -> ClosedLoopSummary:
    """Run the evaluation (writing videos of the first `videos` episodes to out_dir/videos).
    `actor` / `env`: prebuilt ones (`make_actor`, `make_env`), e.g. instrumented; closed here."""
    from tqdm.auto import tqdm

    from dexroam_train.sim.tasks import TASKS

    s = check_settings(s)
    task = TASKS[s.task]
    actor = actor or make_actor(s)
    videos = s.videos if out_dir is not None else 0
    env = env or make_env(s, actor, render=wants_overview(s, out_dir))
    times, records = TimeBreakdown(), []
    bar = tqdm(
        s.seeds,
        desc=f"closed loop ({s.task}, {actor.name})",
        unit="episode",
        disable=not s.progress,
    )
    try:
        for i, seed in enumerate(bar):
            video = out_dir / "videos" / f"episode_{i:03d}_seed_{seed}.mp4" if i < videos else None
            record = run_episode(env, actor, i, seed, times, video, s.video_view)
            records.append(record)
            wins = sum(r.success for r in records)
            bar.set_postfix(success=f"{wins}/{len(records)}", progress=f"{record.progress:.2f}")
            if on_episode is not None:
                on_episode(record)
    finally:
        bar.close()
        env.close()
    times.policy = actor.seconds
    return summarize(
        s.task,
        describe_actor(actor, s),
        records,
        task.milestones,
        settings_record(s, actor),
        times,
    )


def describe_actor(actor: Actor, s: ClosedLoopSettings) -> str:
    if isinstance(actor, PolicyActor):
        return f"{actor.policy.meta['policy_type']} ({Path(s.checkpoint).name})"
    if isinstance(actor, ReplayActor):
        return f"replay ({actor.source})"
    return actor.name


def settings_record(s: ClosedLoopSettings, actor: Actor) -> dict[str, Any]:
    record = {k: v for k, v in s.__dict__.items() if k != "progress"}
    record["action_mode"] = actor.action_mode
    record["image_size"] = list(s.image_size or actor.image_size or DEFAULT_IMAGE_SIZE)
    if isinstance(actor, PolicyActor):
        record["n_action_steps"] = actor.n_action_steps
        record["policy_type"] = actor.policy.meta["policy_type"]
        record["chunks_predicted"] = actor.chunks
    return record


def write_outputs(summary: ClosedLoopSummary, out_dir: Path) -> list[Path]:
    """closed_loop.json, .md, .png; returns them with the videos."""
    out_dir.mkdir(parents=True, exist_ok=True)
    json_name, md_name, png_name = OUTPUT_NAMES
    written = [
        write_json(summary, out_dir / json_name),
        out_dir / md_name,
        plot_summary(summary, out_dir / png_name),
    ]
    written[1].write_text(format_markdown(summary) + "\n")
    written += [Path(e["video"]) for e in summary.per_episode if e["video"]]
    return written
