"""What a closed-loop evaluation reports: the success rate with its 95% Wilson interval, the
per-milestone rates, a JSON and markdown summary, a PNG, and MP4 rollout videos (PyAV).

Plain functions over the per-episode records of `eval.closed_loop`; no simulator, no policy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from statistics import NormalDist
from typing import Any

import numpy as np

from dexroam_train.core.jsonable import to_jsonable


# ---------------------------------------------------------------------- statistics
def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (as fractions in [0, 1]).

    p = k / n, z the normal quantile of (1 + confidence) / 2:
        centre = (p + z^2 / 2n) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)
    Unlike the normal (Wald) interval it stays inside [0, 1] and is not empty at 0 or n
    successes, which matters at the few tens of episodes a simulator evaluation runs."""
    if not isinstance(trials, int) or trials <= 0:
        raise ValueError(f"trials must be an integer > 0, got {trials!r}")
    if not isinstance(successes, int) or not 0 <= successes <= trials:
        raise ValueError(f"successes must be an integer in [0, {trials}], got {successes!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    n, p = float(trials), successes / trials
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # the exact ends at 0 and n successes (rounding can put them a hair outside)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


# ---------------------------------------------------------------------- records
@dataclass
class EpisodeRecord:
    """One rollout: its seed, whether it succeeded (at any step), the milestones it reached
    (latched, in order), its progress (fraction of milestones), steps run, the step of its first
    success (None: never), the seconds it took and its video (if one was written)."""

    index: int
    seed: int
    success: bool
    milestones: dict[str, bool]
    progress: float
    steps: int
    first_success_step: int | None
    seconds: float
    video: str | None = None


@dataclass
class TimeBreakdown:
    """Wall-clock seconds of an evaluation, by where they went. `env_step` is physics plus the
    head cameras' rendering (DexRoamSimEnv renders every observation); `bench/sim.py` splits
    the two."""

    env_reset: float = 0.0
    env_step: float = 0.0
    policy: float = 0.0
    video_render: float = 0.0
    video_write: float = 0.0

    @property
    def total(self) -> float:
        return self.env_reset + self.env_step + self.policy + self.video_render + self.video_write


@dataclass
class ClosedLoopSummary:
    """The evaluation's numbers, as written to closed_loop.json."""

    task: str
    actor: str
    episodes: int
    successes: int
    success_rate: float
    success_ci95: tuple[float, float]
    milestone_rates: dict[str, float]
    mean_progress: float
    mean_steps: float
    seeds: list[int]
    settings: dict[str, Any]
    time_s: dict[str, float]
    per_episode: list[dict[str, Any]] = field(default_factory=list)


def summarize(
    task: str,
    actor: str,
    records: Sequence[EpisodeRecord],
    milestones: Sequence[str],
    settings: dict[str, Any],
    times: TimeBreakdown,
) -> ClosedLoopSummary:
    n = len(records)
    if n == 0:
        raise ValueError("no episodes to summarize")
    k = sum(r.success for r in records)
    return ClosedLoopSummary(
        task=task,
        actor=actor,
        episodes=n,
        successes=k,
        success_rate=k / n,
        success_ci95=wilson_interval(k, n),
        milestone_rates={m: sum(r.milestones[m] for r in records) / n for m in milestones},
        mean_progress=float(np.mean([r.progress for r in records])),
        mean_steps=float(np.mean([r.steps for r in records])),
        seeds=[r.seed for r in records],
        settings=settings,
        time_s={**asdict(times), "total": times.total},
        per_episode=[asdict(r) for r in records],
    )


# ---------------------------------------------------------------------- files
def format_markdown(s: ClosedLoopSummary) -> str:
    lo, hi = s.success_ci95
    lines = [
        f"# Closed-loop evaluation: {s.task}, {s.actor}",
        "",
        f"Success: **{s.successes}/{s.episodes} = {100 * s.success_rate:.1f}%** "
        f"(95% Wilson interval {100 * lo:.1f}% to {100 * hi:.1f}%); seeds "
        f"{s.seeds[0]}..{s.seeds[-1]}; mean progress {s.mean_progress:.2f}, "
        f"mean steps {s.mean_steps:.1f}.",
        "",
        "| milestone | reached |",
        "|---|---|",
        *(f"| {m} | {100 * rate:.1f}% |" for m, rate in s.milestone_rates.items()),
        "",
        "| episode | seed | success | milestones reached | steps | first success | video |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in s.per_episode:
        reached = ", ".join(m for m, ok in e["milestones"].items() if ok) or "none"
        first = "-" if e["first_success_step"] is None else str(e["first_success_step"])
        video = Path(e["video"]).name if e["video"] else "-"
        lines.append(
            f"| {e['index']} | {e['seed']} | {'yes' if e['success'] else 'no'} | {reached} | "
            f"{e['steps']} | {first} | {video} |"
        )
    t = s.time_s
    lines += [
        "",
        f"Time: {t['total']:.1f} s (env reset {t['env_reset']:.1f}, env step incl. head cameras "
        f"{t['env_step']:.1f}, policy {t['policy']:.1f}, video render {t['video_render']:.1f}, "
        f"video write {t['video_write']:.1f}).",
    ]
    return "\n".join(lines)


def write_json(s: ClosedLoopSummary, path: Path) -> Path:
    path.write_text(json.dumps(to_jsonable(asdict(s)), indent=2) + "\n")
    return path


def plot_summary(s: ClosedLoopSummary, path: Path) -> Path:
    """Success rate with its Wilson interval, then one bar per milestone."""
    from dexroam_train.eval.plotting import pyplot, save_figure

    plt = pyplot()
    names = ["success", *s.milestone_rates]
    rates = [s.success_rate, *s.milestone_rates.values()]
    lo, hi = s.success_ci95
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(names), 3.4))
    colors = ["tab:green"] + ["tab:blue"] * len(s.milestone_rates)
    bars = ax.bar(range(len(names)), [100 * r for r in rates], color=colors)
    ax.bar_label(bars, labels=[f"{100 * r:.0f}%" for r in rates], fontsize=8, padding=2)
    ax.errorbar(
        [0],
        [100 * s.success_rate],
        yerr=[[100 * (s.success_rate - lo)], [100 * (hi - s.success_rate)]],
        fmt="none",
        ecolor="black",
        capsize=6,
    )
    ax.set_xticks(range(len(names)), names)
    ax.set_ylim(0, 112)
    ax.set_ylabel("% of episodes")
    ax.set_title(
        f"{s.task}, {s.actor}: {s.successes}/{s.episodes} (95% CI {100 * lo:.0f}-{100 * hi:.0f}%)",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, path)


class VideoWriter:
    """An H.264 MP4 of RGB frames, written with PyAV as they come (no frame buffer). Frame
    sizes are padded to even numbers (yuv420p needs them)."""

    def __init__(self, path: Path, fps: float):
        import av
        from fractions import Fraction

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        self._rate = Fraction(fps).limit_denominator(1000)
        self._stream = None
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        import av

        frame = _even(np.ascontiguousarray(frame, dtype=np.uint8))
        if self._stream is None:
            self._stream = self._container.add_stream("libx264", rate=self._rate)
            self._stream.height, self._stream.width = frame.shape[:2]
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": "23", "preset": "veryfast"}
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._stream is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
        self._container.close()


def _even(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") if h % 2 or w % 2 else frame
