"""Motion smoothness: log dimensionless jerk (LDLJ) and spectral arc length (SPARC).

The paper's pair of "standard" metrics, LDLJ and SPARC with f_c = 10 Hz and amplitude threshold
0.05, is the pair Balasubramanian et al. recommend ("On the analysis of movement smoothness",
J. NeuroEng. Rehabil. 2015; SPARC: IEEE TBME 2012) with their reference implementation's
defaults (zero padding level 4). Both are computed here as that implementation does, from the
same velocity profile v = dx/dt of each scalar channel:

    LDLJ = -ln( (t2 - t1)^3 / v_peak^2 * integral_{t1}^{t2} |d^2 v / dt^2|^2 dt )

(the jerk of x normalized by movement duration and by the peak velocity as its scale; (t2-t1)
is N dt, the jerk second differences of v). A (t2 - t1)^5 / v_peak^2 factor would not be
dimensionless (units s^2). `kind="amplitude"` gives Hogan & Sternad's (2009) normalization
-ln( (t2 - t1)^5 / A^2 * integral ... ), A the peak-to-peak amplitude of x: the same jerk
integral, a different scale. Why velocity is the default, not amplitude: the appendix's text
fits both ("normalized by movement duration and scale"), its SPARC settings identify the
source, whose LDLJ is the peak-velocity form; the published magnitudes (robot -20.3 at SPARC
-7.05, 30 Hz) cannot decide by themselves, since both forms reach -20 at some noise level (see
docs/evaluation.md for the numbers on synthetic data).

SPARC is the negative arc length of the normalized Fourier magnitude spectrum of the velocity,
zero-padded to 2^(ceil(log2 N) + 4) points, restricted to [0, f_c] with f_c = 10 Hz and then
adaptively to the band where the normalized magnitude is >= 0.05 (amplitude threshold); the
frequency axis is normalized by the width of that band.

The paper's protocol (appendix "Motion Smoothness Analysis"): per scalar
channel of the torso, left arm, right arm and head state (9 + 9 + 9 + 2 = 29 channels, pose9 and
yaw/pitch), average per episode, then over episodes. A channel that does not move (zero
amplitude or zero spectrum) has no defined smoothness and is left out of its episode's mean.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dexroam_train.core import layout

SPARC_CUTOFF_HZ = 10.0
SPARC_AMPLITUDE_THRESHOLD = 0.05
SPARC_PAD_LEVEL = 4
SMOOTHNESS_COMPONENTS = ("torso", "arm_left", "arm_right", "head")
_STILL = 1e-9  # amplitude / spectrum below which a channel counts as not moving


# --------------------------------------------------------------------------- single signals
def derivative(x: np.ndarray, dt: float, order: int = 1) -> np.ndarray:
    """order-th time derivative along axis 0 by repeated second-order central differences."""
    out = np.asarray(x, dtype=np.float64)
    for _ in range(order):
        out = np.gradient(out, dt, axis=0, edge_order=2)
    return out


def ldlj_of_velocity(
    velocity: np.ndarray,
    fs: float,
    kind: Literal["velocity", "amplitude"] = "velocity",
    amplitude: float | None = None,
) -> float:
    """Log dimensionless jerk of a velocity profile sampled at `fs` Hz, discretized as the
    reference implementation does: duration N dt, jerk = second differences of the velocity,
    integral = sum * dt.

    kind="velocity" (default): -ln(T^3 / v_peak^2 * int (d^2 v / dt^2)^2 dt);
    kind="amplitude": -ln(T^5 / A^2 * int (d^2 v / dt^2)^2 dt), A = the position's peak-to-peak
    amplitude (required). Returns NaN for a profile that does not move."""
    v = np.asarray(velocity, dtype=np.float64).reshape(-1)
    if len(v) < 3:
        raise ValueError(f"LDLJ needs at least 3 velocity samples, got {len(v)}")
    dt = 1.0 / fs
    duration = len(v) * dt
    jerk_sq_integral = float(np.sum((np.diff(v, 2) / dt**2) ** 2) * dt)
    if kind == "velocity":
        v_peak = float(np.abs(v).max())
        if v_peak < _STILL:
            return float("nan")
        scale = duration**3 / v_peak**2
    elif kind == "amplitude":
        if amplitude is None:
            raise ValueError("kind='amplitude' needs the position amplitude")
        if amplitude < _STILL:
            return float("nan")
        scale = duration**5 / amplitude**2
    else:
        raise ValueError(f"kind must be 'velocity' or 'amplitude', got {kind!r}")
    dlj = scale * jerk_sq_integral
    if dlj <= 0:
        return float("nan")
    return float(-np.log(dlj))


def ldlj(x: np.ndarray, fs: float, kind: Literal["velocity", "amplitude"] = "velocity") -> float:
    """Log dimensionless jerk of a scalar position signal: `ldlj_of_velocity` of its velocity
    dx/dt (the same velocity profile `sparc` uses). kind="velocity": Balasubramanian et al.'s
    peak-velocity normalization (default); kind="amplitude": Hogan & Sternad's, with A the
    peak-to-peak amplitude of x. NaN for a signal that does not move."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if len(x) < 4:
        raise ValueError(f"LDLJ needs at least 4 samples, got {len(x)}")
    return ldlj_of_velocity(derivative(x, 1.0 / fs, 1), fs, kind, float(x.max() - x.min()))


def sparc_of_velocity(
    velocity: np.ndarray,
    fs: float,
    cutoff_hz: float = SPARC_CUTOFF_HZ,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    pad_level: int = SPARC_PAD_LEVEL,
) -> float:
    """SPARC of a velocity profile sampled at `fs` Hz (NaN for an all-zero profile)."""
    v = np.asarray(velocity, dtype=np.float64).reshape(-1)
    if len(v) < 2:
        raise ValueError(f"SPARC needs at least 2 samples, got {len(v)}")
    nfft = int(2 ** (np.ceil(np.log2(len(v))) + pad_level))
    magnitude = np.abs(np.fft.rfft(v, nfft))
    freqs = np.fft.rfftfreq(nfft, d=1.0 / fs)
    peak = magnitude.max()
    if peak < _STILL:
        return float("nan")
    magnitude = magnitude / peak
    keep = freqs <= cutoff_hz
    freqs, magnitude = freqs[keep], magnitude[keep]
    # Adaptive cutoff: the band between the first and last bins above the amplitude threshold.
    above = np.flatnonzero(magnitude >= amplitude_threshold)
    freqs = freqs[above[0] : above[-1] + 1]
    magnitude = magnitude[above[0] : above[-1] + 1]
    if len(freqs) < 2:
        return 0.0
    df = np.diff(freqs) / (freqs[-1] - freqs[0])
    return float(-np.sum(np.sqrt(df**2 + np.diff(magnitude) ** 2)))


def sparc(
    x: np.ndarray,
    fs: float,
    cutoff_hz: float = SPARC_CUTOFF_HZ,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    pad_level: int = SPARC_PAD_LEVEL,
) -> float:
    """SPARC of a scalar position signal: the spectrum of its velocity dx/dt."""
    return sparc_of_velocity(
        derivative(x, 1.0 / fs, 1), fs, cutoff_hz, amplitude_threshold, pad_level
    )


# --------------------------------------------------------------------------- episodes
def smoothness_channels(
    state: np.ndarray, components: Sequence[str] = SMOOTHNESS_COMPONENTS
) -> np.ndarray:
    """(T, 53) state -> (T, C) scalar channels of the given state components, layout order."""
    state = np.asarray(state, dtype=np.float64)
    if state.ndim != 2 or state.shape[1] != layout.STATE_DIM:
        raise ValueError(f"expected a (T, {layout.STATE_DIM}) state, got shape {state.shape}")
    return np.concatenate([state[:, layout.state_slice(c)] for c in components], axis=1)


@dataclass(frozen=True)
class EpisodeSmoothness:
    ldlj: float  # mean over moving channels
    sparc: float
    channels_used: int


def episode_smoothness(
    channels: np.ndarray,
    fs: float,
    cutoff_hz: float = SPARC_CUTOFF_HZ,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    ldlj_kind: Literal["velocity", "amplitude"] = "velocity",
) -> EpisodeSmoothness:
    """LDLJ and SPARC of every (T, C) scalar channel, averaged over the channels that move."""
    channels = np.asarray(channels, dtype=np.float64)
    ldljs = np.array([ldlj(channels[:, c], fs, ldlj_kind) for c in range(channels.shape[1])])
    sparcs = np.array(
        [
            sparc(channels[:, c], fs, cutoff_hz, amplitude_threshold)
            for c in range(channels.shape[1])
        ]
    )
    ok = np.isfinite(ldljs) & np.isfinite(sparcs)
    if not ok.any():
        return EpisodeSmoothness(float("nan"), float("nan"), 0)
    return EpisodeSmoothness(float(ldljs[ok].mean()), float(sparcs[ok].mean()), int(ok.sum()))


def dataset_smoothness(
    states: Iterable[np.ndarray],
    fs: float,
    components: Sequence[str] = SMOOTHNESS_COMPONENTS,
    **kwargs,
) -> dict:
    """Per-episode smoothness of (T, 53) states, then the mean (and std) over episodes."""
    per_episode = [
        episode_smoothness(smoothness_channels(s, components), fs, **kwargs) for s in states
    ]
    valid = [e for e in per_episode if e.channels_used > 0]
    ld = np.array([e.ldlj for e in valid])
    sp = np.array([e.sparc for e in valid])
    return {
        "episodes": len(per_episode),
        "episodes_used": len(valid),
        "ldlj": float(ld.mean()) if len(ld) else float("nan"),
        "ldlj_std": float(ld.std()) if len(ld) else float("nan"),
        "sparc": float(sp.mean()) if len(sp) else float("nan"),
        "sparc_std": float(sp.std()) if len(sp) else float("nan"),
        "per_episode": per_episode,
    }


SOURCE_LABELS = {"human": "Retargeted Human", "robot": "Teleoperated Robot"}


def format_table(results: dict[str, dict[str, dict]]) -> str:
    """Markdown table like the appendix: results[task][source] = dataset_smoothness(...)."""
    lines = [
        "| Task | Data | LDLJ (higher smoother) | SPARC (higher smoother) | episodes |",
        "|---|---|---|---|---|",
    ]
    per_source: dict[str, list[tuple[float, float]]] = {}
    for task, by_source in results.items():
        for source, r in by_source.items():
            label = SOURCE_LABELS.get(source, source)
            lines.append(
                f"| {task} | {label} | {r['ldlj']:.4f} | {r['sparc']:.4f} | {r['episodes_used']} |"
            )
            per_source.setdefault(source, []).append((r["ldlj"], r["sparc"]))
    if len(results) > 1:
        for source, vals in per_source.items():
            arr = np.array(vals)
            lines.append(
                f"| **Average** | {SOURCE_LABELS.get(source, source)} | "
                f"{np.nanmean(arr[:, 0]):.4f} | {np.nanmean(arr[:, 1]):.4f} | - |"
            )
    return "\n".join(lines)
