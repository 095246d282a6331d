"""The one normalization implementation of the project (used by every policy).

Modes (per feature): IDENTITY, MEAN_STD, MIN_MAX (min/max -> [-1, 1]) and QUANTILES
(q01/q99 -> [-1, 1], openpi's quantile normalization). Stats come from LeRobot dataset stats
(`meta/stats.json` style `{feature: {min, max, mean, std, q01, q99, ...}}`).

Stats may be *pooled* (one set for all data) or *per source* (one set per entry of
`layout.SOURCES`, selected per sample by `batch["source_id"]`; a batch without it is "robot",
as stock lerobot-train batches are). Per-source stats are passed as
`{"robot": <lerobot stats>, "human": <lerobot stats>}`.

`Normalizer` is plain tensor state (flat `state_dict()` / `load_state_dict()`), wrapped as
LeRobot processor steps (`DexroamNormalizerProcessorStep`, `DexroamUnnormalizerProcessorStep`) so
that it is saved with the checkpoint's processor files (safetensors) and restored on load.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, NormalizationMode, PipelineFeatureType, PolicyFeature
from lerobot.processor import ProcessorStep, ProcessorStepRegistry
from lerobot.processor import EnvTransition, TransitionKey
from torch import Tensor

from dexroam_train.core import layout

logger = logging.getLogger(__name__)

POOLED = "pooled"
# Which stats each mode needs.
REQUIRED_STATS: dict[NormalizationMode, tuple[str, str]] = {
    NormalizationMode.MEAN_STD: ("mean", "std"),
    NormalizationMode.MIN_MAX: ("min", "max"),
    NormalizationMode.QUANTILES: ("q01", "q99"),
    NormalizationMode.QUANTILE10: ("q10", "q90"),
}
_SEP = "/"  # feature names contain dots, so flat state keys use "/"


def as_mode(mode: str | NormalizationMode) -> NormalizationMode:
    """Accept LeRobot enum values and friendly aliases ("quantile", "min_max", "mean_std")."""
    if isinstance(mode, NormalizationMode):
        return mode
    aliases = {"quantile": "QUANTILES", "quantiles": "QUANTILES", "minmax": "MIN_MAX"}
    key = aliases.get(str(mode).lower(), str(mode).upper())
    try:
        return NormalizationMode(key)
    except ValueError as e:
        valid = [m.value for m in NormalizationMode]
        raise ValueError(f"unknown normalization mode {mode!r}; expected one of {valid}") from e


def is_per_source(stats: Mapping[str, Any] | None) -> bool:
    """True if `stats` is `{source: lerobot_stats}` rather than `{feature: {stat: value}}`."""
    return bool(stats) and all(k in layout.SOURCES for k in stats)


def pool_source_stats(per_source: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> dict:
    """Pool per-source stats into one set (LeRobot's own count-weighted aggregation)."""
    from lerobot.datasets.compute_stats import aggregate_stats

    stats_list = []
    for source, st in per_source.items():
        st = {f: {k: np.asarray(v) for k, v in s.items()} for f, s in st.items()}
        for f, s in st.items():
            if "count" not in s:
                raise ValueError(
                    f"pooling per-source stats needs 'count' (source {source!r}, feature {f!r})"
                )
        stats_list.append(st)
    return aggregate_stats(stats_list)


def modes_from_feature_types(
    features: Mapping[str, PolicyFeature], norm_map: Mapping[Any, Any]
) -> dict[str, NormalizationMode]:
    """Per-feature modes from a LeRobot-style `normalization_mapping` keyed by feature type."""
    modes = {}
    for key, ft in features.items():
        type_key = ft.type if ft.type in norm_map else ft.type.value
        modes[key] = as_mode(norm_map.get(type_key, NormalizationMode.IDENTITY))
    return modes


def _to_tensor(value: Any, *, where: str) -> Tensor:
    t = torch.as_tensor(np.asarray(value, dtype=np.float32)).reshape(-1)
    if not torch.isfinite(t).all():
        raise ValueError(f"non-finite normalization stat {where}")
    return t


# A dimension whose stats span less than this (a joint that never moves in the data, one source's
# constant base command under per-source stats) keeps its units: scale 1 instead of ~0, so a value
# off the constant is not blown up by 1e8 at training or deployment time.
DEGENERATE_SCALE = 1e-6


def _unit_if_degenerate(scale: Tensor) -> Tensor:
    return torch.where(scale.abs() < DEGENERATE_SCALE, torch.ones_like(scale), scale)


class Normalizer:
    """Normalize / unnormalize features with pooled or per-source stats.

    Internally every normalized feature holds, per source in `self.sources`, an affine map
    `x_norm = (x - offset) / scale` (mean/std, or the [-1, 1] maps of min-max and quantiles,
    all rewritten as offset/scale) stacked as `(num_sources, dim)` tensors, so that per-sample
    selection is one index by `source_id`.
    """

    def __init__(
        self,
        modes: Mapping[str, str | NormalizationMode],
        stats: Mapping[str, Any] | None,
        *,
        per_source: bool = False,
        eps: float = 1e-8,
    ) -> None:
        self.modes = {k: as_mode(m) for k, m in modes.items()}
        self.per_source = per_source
        self.eps = eps
        self.sources: tuple[str, ...] = layout.SOURCES if per_source else (POOLED,)
        self.offset: dict[str, Tensor] = {}
        self.scale: dict[str, Tensor] = {}
        if stats:
            self.set_stats(stats)

    # ----- building from dataset stats -----------------------------------------------------
    def set_stats(self, stats: Mapping[str, Any]) -> None:
        by_source = self._stats_by_source(stats)
        self.offset.clear()
        self.scale.clear()
        for key, mode in self.modes.items():
            if mode is NormalizationMode.IDENTITY:
                continue
            offsets, scales = [], []
            for source in self.sources:
                src_stats = by_source[source]
                if key not in src_stats:
                    raise KeyError(
                        f"normalization stats for source {source!r} lack feature {key!r} "
                        f"(have {sorted(src_stats)})"
                    )
                off, sc = self._affine(mode, src_stats[key], where=f"{source}/{key}")
                offsets.append(off)
                scales.append(sc)
            self.offset[key] = torch.stack(offsets)
            self.scale[key] = torch.stack(scales)

    def _stats_by_source(self, stats: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
        if is_per_source(stats):
            if not self.per_source:
                return {POOLED: pool_source_stats(stats)}
            missing = [s for s in self.sources if s not in stats]
            if missing:
                raise KeyError(f"per-source stats lack sources {missing} (have {sorted(stats)})")
            return dict(stats)
        if self.per_source:
            logger.warning(
                "per-source normalization requested but only pooled stats given: "
                "every source uses the pooled stats"
            )
        return {s: stats for s in self.sources}

    def _affine(
        self, mode: NormalizationMode, st: Mapping[str, Any], *, where: str
    ) -> tuple[Tensor, Tensor]:
        lo_name, hi_name = REQUIRED_STATS[mode]
        for name in (lo_name, hi_name):
            if name not in st:
                raise KeyError(
                    f"{mode.value} normalization needs stat {name!r} for {where} (have {sorted(st)})"
                )
        lo = _to_tensor(st[lo_name], where=f"{where}/{lo_name}")
        hi = _to_tensor(st[hi_name], where=f"{where}/{hi_name}")
        if mode is NormalizationMode.MEAN_STD:
            return lo, _unit_if_degenerate(hi + self.eps)
        # [lo, hi] -> [-1, 1]:  x_norm = (x - (hi+lo)/2) / ((hi-lo)/2)
        return (hi + lo) / 2, _unit_if_degenerate((hi - lo) / 2)

    # ----- applying ---------------------------------------------------------------------
    def _select(self, key: str, x: Tensor, source_id: Tensor | None) -> tuple[Tensor, Tensor]:
        off = self.offset[key].to(device=x.device, dtype=x.dtype)
        sc = self.scale[key].to(device=x.device, dtype=x.dtype)
        if x.shape[-1] != off.shape[-1]:
            raise ValueError(
                f"feature {key!r}: stats have dim {off.shape[-1]}, tensor {tuple(x.shape)}"
            )
        if not self.per_source:
            return off[0], sc[0]
        if source_id is None or x.ndim == 1:
            idx = (
                layout.source_id("robot")
                if source_id is None
                else int(torch.as_tensor(source_id).reshape(-1)[0])
            )
            return off[idx], sc[idx]
        sid = torch.as_tensor(source_id, device=x.device).long().reshape(-1)
        if sid.numel() != x.shape[0]:
            raise ValueError(
                f"source_id has {sid.numel()} entries for a batch of {x.shape[0]} ({key!r})"
            )
        if (sid < 0).any() or (sid >= len(self.sources)).any():
            raise ValueError(f"source_id out of range [0, {len(self.sources)}): {sid.tolist()}")
        shape = (x.shape[0],) + (1,) * (x.ndim - 2) + (x.shape[-1],)
        return off[sid].reshape(shape), sc[sid].reshape(shape)

    def normalize(self, key: str, x: Tensor, source_id: Tensor | None = None) -> Tensor:
        if key not in self.offset:
            return x
        off, sc = self._select(key, x, source_id)
        return (x - off) / sc

    def unnormalize(self, key: str, x: Tensor, source_id: Tensor | None = None) -> Tensor:
        if key not in self.offset:
            return x
        off, sc = self._select(key, x, source_id)
        return x * sc + off

    def normalize_batch(self, batch: Mapping[str, Any]) -> dict[str, Any]:
        """Normalize every known feature present in `batch` (a flat LeRobot batch)."""
        out = dict(batch)
        sid = batch.get(layout.SOURCE_ID_KEY)
        for key in self.offset:
            if key in out and isinstance(out[key], Tensor):
                out[key] = self.normalize(key, out[key], sid)
        return out

    # ----- persistence ------------------------------------------------------------------
    def state_dict(self) -> dict[str, Tensor]:
        flat = {}
        for key in self.offset:
            for i, source in enumerate(self.sources):
                flat[f"{key}{_SEP}{source}{_SEP}offset"] = self.offset[key][i].cpu().contiguous()
                flat[f"{key}{_SEP}{source}{_SEP}scale"] = self.scale[key][i].cpu().contiguous()
        return flat

    def load_state_dict(self, state: Mapping[str, Tensor]) -> None:
        offset: dict[str, dict[str, Tensor]] = {}
        scale: dict[str, dict[str, Tensor]] = {}
        for flat_key, t in state.items():
            key, source, what = flat_key.rsplit(_SEP, 2)
            (offset if what == "offset" else scale).setdefault(key, {})[source] = t.float().cpu()
        self.offset = {k: torch.stack([v[s] for s in self.sources]) for k, v in offset.items()}
        self.scale = {k: torch.stack([scale[k][s] for s in self.sources]) for k in offset}


# ----- LeRobot processor steps ---------------------------------------------------------------
def _features_from_json(features: Mapping[str, Any]) -> dict[str, PolicyFeature]:
    out = {}
    for k, ft in features.items():
        if isinstance(ft, PolicyFeature):
            out[k] = ft
        else:
            out[k] = PolicyFeature(type=FeatureType(ft["type"]), shape=tuple(ft["shape"]))
    return out


@dataclass
class _NormalizerStepBase(ProcessorStep):
    """Shared config/state of the two steps; `modes` maps feature key -> NormalizationMode."""

    modes: dict[str, str] = field(default_factory=dict)
    stats: dict[str, Any] | None = None
    per_source: bool = False
    eps: float = 1e-8

    def __post_init__(self) -> None:
        self.modes = {k: as_mode(v).value for k, v in self.modes.items()}
        self.normalizer = Normalizer(
            self.modes, self.stats, per_source=self.per_source, eps=self.eps
        )
        self._stats_explicit = bool(self.stats)
        self.stats = None  # stats live in the state dict (safetensors), not in the json config

    def get_config(self) -> dict[str, Any]:
        return {"modes": dict(self.modes), "per_source": self.per_source, "eps": self.eps}

    def state_dict(self) -> dict[str, Tensor]:
        return self.normalizer.state_dict()

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        if self._stats_explicit:  # explicit stats override (as LeRobot's normalizer does)
            return
        self.normalizer.load_state_dict(state)

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


@ProcessorStepRegistry.register(name="dexroam_normalizer")
@dataclass
class DexroamNormalizerProcessorStep(_NormalizerStepBase):
    """Normalizes observations and (when present) the action target of a transition."""

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        transition = transition.copy()
        comp = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        sid = comp.get(layout.SOURCE_ID_KEY)
        obs = transition.get(TransitionKey.OBSERVATION)
        if obs:
            obs = dict(obs)
            for key in self.normalizer.offset:
                if key in obs and isinstance(obs[key], Tensor):
                    obs[key] = self.normalizer.normalize(key, obs[key], sid)
            transition[TransitionKey.OBSERVATION] = obs
        action = transition.get(TransitionKey.ACTION)
        if isinstance(action, Tensor):
            transition[TransitionKey.ACTION] = self.normalizer.normalize(
                layout.ACTION_KEY, action, sid
            )
        return transition


@ProcessorStepRegistry.register(name="dexroam_unnormalizer")
@dataclass
class DexroamUnnormalizerProcessorStep(_NormalizerStepBase):
    """Unnormalizes the policy's action output. The postprocessor sees only the action, so the
    source whose stats are used is configured (`source`, default the robot: deployment)."""

    source: str = "robot"

    def get_config(self) -> dict[str, Any]:
        return {**super().get_config(), "source": self.source}

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        transition = transition.copy()
        action = transition.get(TransitionKey.ACTION)
        if isinstance(action, Tensor):
            sid = torch.full(
                (action.shape[0],) if action.ndim > 1 else (1,), layout.source_id(self.source)
            )
            transition[TransitionKey.ACTION] = self.normalizer.unnormalize(
                layout.ACTION_KEY, action, sid
            )
        return transition


def make_normalizer_steps(
    features: Mapping[str, PolicyFeature],
    norm_map: Mapping[Any, Any],
    dataset_stats: Mapping[str, Any] | None,
    *,
    per_source: bool = False,
    output_source: str = "robot",
) -> tuple[DexroamNormalizerProcessorStep, DexroamUnnormalizerProcessorStep]:
    """The (normalize, unnormalize) pair a policy's processor factory puts in its pipelines.
    Visual features are never normalized here (vision.py owns image normalization)."""
    features = _features_from_json(features)
    modes = {
        k: m.value
        for k, m in modes_from_feature_types(features, norm_map).items()
        if features[k].type is not FeatureType.VISUAL
    }
    stats = dict(dataset_stats) if dataset_stats else None
    if stats and not is_per_source(
        stats
    ):  # keep only what we normalize (stats.json has images too)
        stats = {k: v for k, v in stats.items() if k in modes}
    pre = DexroamNormalizerProcessorStep(modes=modes, stats=stats, per_source=per_source)
    out_modes = {k: v for k, v in modes.items() if features[k].type is FeatureType.ACTION}
    post = DexroamUnnormalizerProcessorStep(
        modes=out_modes,
        stats={k: v for k, v in stats.items() if k in out_modes}
        if stats and not is_per_source(stats)
        else stats,
        per_source=per_source,
        source=output_source,
    )
    return pre, post
