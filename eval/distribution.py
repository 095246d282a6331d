"""Human-robot action distribution metrics, exactly as the paper's appendix describes them.

Pipeline (appendix "Human-Robot Action Distribution Analysis"):

1. Per source, sample up to 256 frames per episode (without replacement), then cap the source at
   4,000 frames; downsample every participating source to the same count (balanced sources).
2. Pool the balanced sources and normalize each dimension robustly:
   (a - median) / max(IQR / 1.349, 1e-3).
3. MMD: biased V-statistic with one Gaussian RBF kernel k(x, y) = exp(-||x-y||^2 / (2b)), b = the
   median pairwise squared Euclidean distance of the pooled normalized samples (or given).
4. SWD: L = 128 random directions ~ N(0, I) normalized to unit length, per direction the mean
   absolute difference of the sorted projections, averaged over directions.
5. PCA on at most 6,000 balanced normalized samples, first two components for the figure.

Every function is plain numpy in, numbers out. The heavy kernels (pairwise distances, exp) go
through torch so that both cores are used; results are float64.
"""

from __future__ import annotations

import contextlib
import os
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from dexroam_train.eval.plotting import pyplot, save_figure

MAX_FRAMES_PER_EPISODE = 256
MAX_FRAMES_PER_SOURCE = 4000
MAX_PCA_SAMPLES = 6000
NUM_DIRECTIONS = 128
IQR_TO_SIGMA = 1.349
SCALE_FLOOR = 1e-3


# --------------------------------------------------------------------------- sampling
def sample_episode_frames(
    episodes: Sequence[np.ndarray],
    rng: np.random.Generator,
    max_per_episode: int = MAX_FRAMES_PER_EPISODE,
    max_per_source: int = MAX_FRAMES_PER_SOURCE,
) -> np.ndarray:
    """Up to `max_per_episode` random frames of each (T_i, D) episode (without replacement),
    concatenated, then capped at `max_per_source` frames (without replacement)."""
    if len(episodes) == 0:
        raise ValueError("no episodes given")
    parts = []
    for i, ep in enumerate(episodes):
        ep = np.asarray(ep, dtype=np.float64)
        if ep.ndim != 2:
            raise ValueError(f"episode {i}: expected (T, D) array, got shape {ep.shape}")
        if len(ep) > max_per_episode:
            idx = np.sort(rng.choice(len(ep), size=max_per_episode, replace=False))
            ep = ep[idx]
        parts.append(ep)
    frames = np.concatenate(parts, axis=0)
    if len(frames) > max_per_source:
        frames = frames[np.sort(rng.choice(len(frames), size=max_per_source, replace=False))]
    return frames


def balance(sources: Sequence[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
    """Downsample every source (without replacement) to the size of the smallest one."""
    n = min(len(s) for s in sources)
    if n == 0:
        raise ValueError("a source has no frames")
    out = []
    for s in sources:
        s = np.asarray(s, dtype=np.float64)
        out.append(s if len(s) == n else s[np.sort(rng.choice(len(s), size=n, replace=False))])
    return out


# --------------------------------------------------------------------------- normalization
@dataclass(frozen=True)
class RobustStats:
    median: np.ndarray  # (D,)
    scale: np.ndarray  # (D,) max(IQR / 1.349, floor)

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=np.float64) - self.median) / self.scale


def robust_stats(pooled: np.ndarray, floor: float = SCALE_FLOOR) -> RobustStats:
    """Per-dimension median and max((Q75 - Q25) / 1.349, floor) of (N, D) pooled samples
    (numpy's default linear percentile interpolation)."""
    pooled = np.asarray(pooled, dtype=np.float64)
    q25, med, q75 = np.percentile(pooled, [25.0, 50.0, 75.0], axis=0)
    return RobustStats(median=med, scale=np.maximum((q75 - q25) / IQR_TO_SIGMA, floor))


# --------------------------------------------------------------------------- MMD
_CHUNK = 1 << 20  # entries per pass when scanning the distance matrix (cache-sized blocks)


def _order_statistics(flat: np.ndarray, ranks: tuple[int, int]) -> tuple[float, float] | None:
    """Exact values at two adjacent 0-based ranks of `flat` without sorting all of it: bracket
    them with quantiles of a fixed random subsample, count the entries below the bracket, sort
    only the entries inside. Returns None when the bracket misses (caller falls back)."""
    gen = np.random.default_rng(12345)  # fixed: the result is exact either way
    sample = flat[gen.integers(0, flat.size, 200_000)]
    p = ranks[0] / flat.size
    lo, hi = np.quantile(sample, [max(p - 0.006, 0.0), min(p + 0.006, 1.0)])
    below, inside = 0, []
    for start in range(0, flat.size, _CHUNK):
        block = flat[start : start + _CHUNK]
        is_below = block < lo
        below += int(np.count_nonzero(is_below))
        in_bracket = block <= hi
        in_bracket ^= is_below  # lo <= v <= hi
        inside.append(block[in_bracket])
    values = np.sort(np.concatenate(inside))
    i, j = ranks[0] - below, ranks[1] - below
    if i < 0 or j >= len(values):
        return None
    return float(values[i]), float(values[j])


def median_sq_distance(samples: np.ndarray) -> float:
    """The bandwidth rule: median pairwise squared Euclidean distance (pairs i < j)."""
    samples = np.ascontiguousarray(samples, dtype=np.float64)
    with _torch_threads(None):
        buf, _ = _pair_distances(samples[:1], samples[1:])
    return _median_of_pairs(buf)


_BLOCK = 1024  # rows per block of the pairwise-distance computation


def _pair_distances(x: np.ndarray, y: np.ndarray, block: int = _BLOCK) -> tuple[np.ndarray, dict]:
    """Squared distances of every unordered pair {p, q}, p != q, of the pooled set [x; y], in one
    flat float64 buffer of N (N - 1) / 2 values, plus the buffer ranges holding x-x, y-y and
    x-y pairs. Only block pairs (i <= j) are computed: half the work of the full matrix."""
    z = np.concatenate([x, y], axis=0)
    n_x, N = len(x), len(x) + len(y)
    sq = torch.from_numpy((z * z).sum(axis=1))
    zt = torch.from_numpy(z)
    zt_m2 = zt * -2.0  # -2 a.b comes out of the product directly (one pass less per block)
    # Blocks never straddle the x/y boundary, so every block pair is all x-x, y-y or x-y.
    blocks = [(s, min(s + block, n_x), "x") for s in range(0, n_x, block)]
    blocks += [(s, min(s + block, N), "y") for s in range(n_x, N, block)]
    buf = np.empty(N * (N - 1) // 2)
    tbuf = torch.from_numpy(buf)
    ranges: dict[str, list[tuple[int, int]]] = {"xx": [], "yy": [], "xy": []}
    pos = 0
    for a, (s0, e0, l0) in enumerate(blocks):
        for s1, e1, l1 in blocks[a:]:
            kind = "xy" if l0 != l1 else l0 + l1
            if s0 == s1:  # diagonal block: strict upper triangle only
                d = zt_m2[s0:e0] @ zt[s0:e0].T
                d.add_(sq[s0:e0, None]).add_(sq[None, s0:e0]).clamp_(min=0.0)
                iu = torch.triu_indices(e0 - s0, e0 - s0, offset=1)
                vals = d[iu[0], iu[1]]
                k = vals.numel()
                tbuf[pos : pos + k] = vals
            else:  # off-diagonal block: written straight into the buffer
                k = (e0 - s0) * (e1 - s1)
                d = tbuf[pos : pos + k].view(e0 - s0, e1 - s1)
                torch.mm(zt_m2[s0:e0], zt[s1:e1].T, out=d)
                d.add_(sq[s0:e0, None]).add_(sq[None, s1:e1]).clamp_(min=0.0)
            ranges[kind].append((pos, pos + k))
            pos += k
    assert pos == len(buf)
    return buf, ranges


def _median_of_pairs(buf: np.ndarray) -> float:
    """Exact median of a flat array (mean of the two middle order statistics when even)."""
    m = len(buf)
    if m == 0:
        raise ValueError("need at least two samples for the median pairwise distance")
    ranks = ((m - 1) // 2, m // 2)
    found = _order_statistics(buf, ranks) if m > 4 * _CHUNK else None
    if found is None:
        part = np.partition(buf, list(set(ranks)))
        found = (float(part[ranks[0]]), float(part[ranks[1]]))
    return 0.5 * (found[0] + found[1])


@contextlib.contextmanager
def _torch_threads(threads: int | None):
    """Intra-op threads for the kernel computation. None = automatic: all cores when the machine
    is idle, one thread when it is already busy (load average >= cores), where OpenMP/BLAS
    threads competing with other processes make the matrix work several times slower."""
    if threads is None:
        cores = os.cpu_count() or 1
        busy = hasattr(os, "getloadavg") and os.getloadavg()[0] >= cores
        threads = 1 if busy else torch.get_num_threads()
    before = torch.get_num_threads()
    torch.set_num_threads(max(int(threads), 1))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def mmd_rbf(
    x: np.ndarray, y: np.ndarray, bandwidth: float | None = None, threads: int | None = None
) -> tuple[float, float]:
    """Biased (V-statistic) MMD with k(a, b) = exp(-||a - b||^2 / (2 b)).

    Returns (mmd, bandwidth). `bandwidth=None` uses the median pairwise squared distance of the
    pooled samples [x; y] (pairs p != q). MMD = sqrt(max(mean Kxx + mean Kyy - 2 mean Kxy, 0))
    with the means over all n^2 (m^2, nm) ordered pairs, diagonal included (k = 1 there)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be (n, D) and (m, D), got {x.shape} and {y.shape}")
    n, m = len(x), len(y)
    if n == 0 or m == 0:
        raise ValueError("MMD needs non-empty sets")
    with _torch_threads(threads):
        buf, ranges = _pair_distances(x, y)
        b = _median_of_pairs(buf) if bandwidth is None else float(bandwidth)
        if not b > 0:
            raise ValueError(f"bandwidth must be positive, got {b}")
        tbuf = torch.from_numpy(buf)
        tbuf.mul_(-1.0 / (2.0 * b)).exp_()  # kernel values in place
        sums = {k: sum(float(tbuf[a:e].sum()) for a, e in r) for k, r in ranges.items()}
    # Unordered pairs appear once: x-x and y-y sums count twice, plus the diagonal (k = 1).
    kxx = (2.0 * sums["xx"] + n) / n**2
    kyy = (2.0 * sums["yy"] + m) / m**2
    kxy = sums["xy"] / (n * m)
    return float(np.sqrt(max(kxx + kyy - 2.0 * kxy, 0.0))), b


# --------------------------------------------------------------------------- SWD
def random_directions(
    dim: int, num: int = NUM_DIRECTIONS, rng: np.random.Generator | None = None
) -> np.ndarray:
    """(num, dim) directions drawn from N(0, I) and normalized to unit length."""
    rng = np.random.default_rng(0) if rng is None else rng
    theta = rng.standard_normal((num, dim))
    return theta / np.linalg.norm(theta, axis=1, keepdims=True)


def sliced_wasserstein(
    x: np.ndarray,
    y: np.ndarray,
    directions: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    num_directions: int = NUM_DIRECTIONS,
) -> float:
    """First-order sliced Wasserstein distance between equally sized sets (n, D):
    mean over unit directions of mean_i |sort(x theta)_i - sort(y theta)_i|."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be (n, D) and (n, D), got {x.shape} and {y.shape}")
    if len(x) != len(y):
        raise ValueError(f"SWD needs balanced sets, got {len(x)} and {len(y)} samples")
    if directions is None:
        directions = random_directions(x.shape[1], num_directions, rng)
    # (L, n) projections: each direction's samples contiguous, sorted along the last axis.
    px = np.sort(directions @ x.T, axis=1)
    py = np.sort(directions @ y.T, axis=1)
    return float(np.abs(px - py).mean())


# --------------------------------------------------------------------------- PCA
@dataclass(frozen=True)
class PCA2:
    mean: np.ndarray  # (D,)
    components: np.ndarray  # (k, D) rows = principal axes
    explained_variance_ratio: np.ndarray  # (k,)

    def transform(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x, dtype=np.float64) - self.mean) @ self.components.T


def fit_pca(samples: np.ndarray, k: int = 2) -> PCA2:
    """PCA by SVD of the centered samples; component signs fixed (largest |loading| positive)."""
    samples = np.asarray(samples, dtype=np.float64)
    mean = samples.mean(axis=0)
    _, s, vt = np.linalg.svd(samples - mean, full_matrices=False)
    comps = vt[:k]
    signs = np.sign(comps[np.arange(len(comps)), np.argmax(np.abs(comps), axis=1)])
    comps = comps * signs[:, None]
    var = s**2
    return PCA2(mean, comps, var[:k] / max(var.sum(), 1e-300))


# --------------------------------------------------------------------------- one comparison
@dataclass
class StageResult:
    """Metrics of one human-vs-robot comparison (one alignment stage)."""

    name: str
    mmd: float
    swd: float
    bandwidth: float
    n_per_source: int
    stats: RobustStats
    human: np.ndarray = field(repr=False)  # balanced, normalized (n, D)
    robot: np.ndarray = field(repr=False)
    pca: PCA2 | None = field(default=None, repr=False)
    pca_human: np.ndarray | None = field(default=None, repr=False)  # (m, 2)
    pca_robot: np.ndarray | None = field(default=None, repr=False)

    def summary(self) -> dict:
        return {
            "stage": self.name,
            "mmd": self.mmd,
            "swd": self.swd,
            "bandwidth": self.bandwidth,
            "n_per_source": self.n_per_source,
        }


def compare_sources(
    human_episodes: Sequence[np.ndarray],
    robot_episodes: Sequence[np.ndarray],
    name: str = "stage",
    seed: int = 0,
    bandwidth: float | None = None,
    max_per_episode: int = MAX_FRAMES_PER_EPISODE,
    max_per_source: int = MAX_FRAMES_PER_SOURCE,
    num_directions: int = NUM_DIRECTIONS,
    max_pca_samples: int = MAX_PCA_SAMPLES,
    with_pca: bool = True,
    stats: RobustStats | None = None,
) -> StageResult:
    """The appendix protocol for one stage: per-episode frames -> balanced sources -> pooled
    robust normalization -> MMD, SWD (and PCA). One seed drives frame sampling, directions
    and the PCA subsample; pass a different seed per stage so that directions are independent.
    `stats` and `bandwidth` given (another stage's): compare in that stage's normalized space
    with its kernel, as the appendix does for the raw vs aligned relative actions (a bandwidth
    only means something in the coordinates it was estimated in)."""
    rng = np.random.default_rng(seed)
    h = sample_episode_frames(human_episodes, rng, max_per_episode, max_per_source)
    r = sample_episode_frames(robot_episodes, rng, max_per_episode, max_per_source)
    h, r = balance([h, r], rng)
    if stats is None:
        stats = robust_stats(np.concatenate([h, r], axis=0))
    hn, rn = stats.normalize(h), stats.normalize(r)
    mmd, b = mmd_rbf(hn, rn, bandwidth)
    swd = sliced_wasserstein(hn, rn, random_directions(hn.shape[1], num_directions, rng))
    result = StageResult(name, mmd, swd, b, len(hn), stats, hn, rn)
    if with_pca:
        per_source = min(len(hn), max_pca_samples // 2)
        hp, rp = hn, rn
        if per_source < len(hn):
            hp = hn[np.sort(rng.choice(len(hn), per_source, replace=False))]
            rp = rn[np.sort(rng.choice(len(rn), per_source, replace=False))]
        pca = fit_pca(np.concatenate([hp, rp], axis=0))
        result.pca, result.pca_human, result.pca_robot = pca, pca.transform(hp), pca.transform(rp)
    return result


def reduction_percent(before: float, after: float) -> float:
    """Relative reduction (before - after) / before in percent (the paper's 41.7 % / 31.1 %)."""
    return float("nan") if before == 0 else 100.0 * (before - after) / before


def format_table(rows: Sequence[dict]) -> str:
    """Markdown table. rows: {"task", "stage0": StageResult | None, "aligned": StageResult}."""
    lines = [
        "| task | MMD retargeted-abs | MMD aligned | MMD reduction | SWD retargeted-abs "
        "| SWD aligned | SWD reduction | n/source |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        a, s0 = row["aligned"], row.get("stage0")
        if s0 is None:
            lines.append(
                f"| {row['task']} | - | {a.mmd:.4f} | - | - | {a.swd:.4f} | - | {a.n_per_source} |"
            )
        else:
            lines.append(
                f"| {row['task']} | {s0.mmd:.4f} | {a.mmd:.4f} | "
                f"{reduction_percent(s0.mmd, a.mmd):.1f}% | {s0.swd:.4f} | {a.swd:.4f} | "
                f"{reduction_percent(s0.swd, a.swd):.1f}% | {a.n_per_source} |"
            )
    return "\n".join(lines)


# --------------------------------------------------------------------------- figure
def _scatter_with_marginals(fig, spec, result: StageResult, title: str) -> None:
    from matplotlib.gridspec import GridSpecFromSubplotSpec

    gs = GridSpecFromSubplotSpec(
        2,
        2,
        subplot_spec=spec,
        width_ratios=(4, 1),
        height_ratios=(1, 4),
        wspace=0.05,
        hspace=0.05,
    )
    ax = fig.add_subplot(gs[1, 0])
    top = fig.add_subplot(gs[0, 0], sharex=ax)
    right = fig.add_subplot(gs[1, 1], sharey=ax)
    both = np.concatenate([result.pca_human, result.pca_robot], axis=0)
    bins_x = np.linspace(both[:, 0].min(), both[:, 0].max(), 50)
    bins_y = np.linspace(both[:, 1].min(), both[:, 1].max(), 50)
    for pts, label, color in (
        (result.pca_robot, "robot", "tab:blue"),
        (result.pca_human, "human", "tab:orange"),
    ):
        ax.scatter(pts[:, 0], pts[:, 1], s=3, alpha=0.35, color=color, label=label, linewidths=0)
        # one filled outline per marginal instead of 49 bar patches (10x faster to draw)
        top.hist(
            pts[:, 0], bins=bins_x, density=True, alpha=0.5, color=color, histtype="stepfilled"
        )
        right.hist(
            pts[:, 1],
            bins=bins_y,
            density=True,
            alpha=0.5,
            color=color,
            orientation="horizontal",
            histtype="stepfilled",
        )
    evr = result.pca.explained_variance_ratio
    # the PCA runs on the robustly normalized actions: axes in robust-sigma units
    ax.set_xlabel(f"PC1 (robust σ; {100 * evr[0]:.1f}% of variance)", fontsize=9)
    ax.set_ylabel(f"PC2 (robust σ; {100 * evr[1]:.1f}% of variance)", fontsize=9)
    ax.legend(loc="best", markerscale=4, fontsize=8)
    # a long task instruction wraps: panels side by side would print over each other
    wrapped = "\n".join(textwrap.wrap(title, 48))
    top.set_title(f"{wrapped}\nMMD {result.mmd:.4f}  SWD {result.swd:.4f}", fontsize=9)
    top.axis("off")
    right.axis("off")


def plot_pca(
    results: Sequence[StageResult], path: str | Path, titles: Sequence[str] | None = None
) -> Path:
    """One column per stage (e.g. retargeted absolute | fully aligned): PCA scatter of human and
    robot normalized actions with marginal histograms along both axes, as in the paper's figure."""
    from matplotlib.gridspec import GridSpec

    plt = pyplot()
    results = [r for r in results if r.pca is not None]
    if not results:
        raise ValueError("no stage result carries a PCA (compare_sources(with_pca=True))")
    titles = list(titles) if titles is not None else [r.name for r in results]
    fig = plt.figure(figsize=(4.5 * len(results), 4.5))
    grid = GridSpec(1, len(results), figure=fig, wspace=0.3)
    for i, (res, title) in enumerate(zip(results, titles)):
        _scatter_with_marginals(fig, grid[0, i], res, title)
    return save_figure(fig, path, dpi=120, tight=True)


def plot_pca_grid(
    grid: Sequence[Sequence[StageResult | None]],
    path: str | Path,
    row_titles: Sequence[str],
    col_titles: Sequence[str],
) -> Path:
    """The paper's figure layout: one row per stage (top: retargeted absolute, bottom: fully
    aligned), one column per task, each cell a PCA scatter with marginals."""
    from matplotlib.gridspec import GridSpec

    plt = pyplot()
    rows, cols = len(grid), max(len(r) for r in grid)
    fig = plt.figure(figsize=(4.2 * cols, 4.2 * rows))
    spec = GridSpec(rows, cols, figure=fig, wspace=0.3, hspace=0.35)
    for i, row in enumerate(grid):
        for j, res in enumerate(row):
            if res is not None and res.pca is not None:
                _scatter_with_marginals(fig, spec[i, j], res, f"{col_titles[j]}: {row_titles[i]}")
    return save_figure(fig, path, dpi=110, tight=True)


def plot_metric_bars(rows: Sequence[dict], path: str | Path) -> Path:
    """MMD and SWD per task before (retargeted absolute) and after (fully aligned) alignment,
    like the paper's bar figure. rows: {"task", "stage0": StageResult | None, "aligned": ...}."""
    plt = pyplot()
    tasks = [r["task"] for r in rows]
    x = np.arange(len(tasks))
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.6 * len(tasks)) * 2, 3.6))
    for ax, metric in zip(axes, ("mmd", "swd")):
        before = [
            getattr(r["stage0"], metric) if r.get("stage0") is not None else np.nan for r in rows
        ]
        after = [getattr(r["aligned"], metric) for r in rows]
        ax.bar(x - 0.2, before, 0.4, label="retargeted absolute", color="tab:gray")
        ax.bar(x + 0.2, after, 0.4, label="fully aligned", color="tab:green")
        ax.set_xticks(x, tasks, rotation=15, fontsize=8)
        ax.set_xlabel("task")
        # MMD of an RBF kernel is unitless; SWD is a distance in the robustly normalized space
        ax.set_ylabel("MMD (unitless)" if metric == "mmd" else "SWD (robust σ units)")
        ax.set_title(metric.upper())
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
