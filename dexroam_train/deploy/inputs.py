"""What clients send -> the runtime's canonical observation (openpi's "input transforms").

The runtime takes one canonical observation: `layout.IMAGE_KEYS` as (H, W, 3) uint8 RGB,
`layout.STATE_KEY` (53,) float32 and "task" (str). Clients name and shape things their own way:

- openpi clients (websocket server): a flat map. `InputMapping` says which client keys feed
  which input, the first key present winning; the default accepts a DexRoam robot's openpi
  client (`observation/images/head_stereo_left`, `observation/images/head_stereo_right`,
  `observation/state`, `prompt`) and the canonical keys themselves. Images may be (H, W, 3)
  uint8, float in [0, 1], or channels-first (3, H, W); prompts str or bytes. A mapping can be
  loaded from JSON (`--input-map file.json`, `InputMapping.from_file`), e.g.
  ``{"images": {"observation.images.head_stereo_left": ["cam/left"], ...},
  "state": ["joints"], "task": ["instruction"]}`` (keys left out keep their defaults).
- Isaac-GR00T clients (ZMQ server): the DexRoam modality layout, nested
  (``{"video": {"head_stereo_left": (B, T, H, W, 3)}, "state": {"left_arm": (B, T, 9), ...},
  "language": {"annotation.human.task_description": [[str]]}}``) or flat (``"video.<key>"``,
  ``"state.<key>"``, the language key -> ``[str] * B``). The state parts are concatenated in the
  53-D order; the last time step is the current one. Actions go back per action key, (B, H, D).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.client import keys as wire_keys
from dexroam_train.policies.runtime import TASK_KEY

SEED_KEY = "seed"  # optional int in an openpi observation / GR00T options: fixes the sampling noise


class InputError(ValueError):
    """An observation a client sent that cannot be mapped; names the client's key."""


# ---------------------------------------------------------------------------- single values
def to_hwc_uint8(image: Any, key: str) -> np.ndarray:
    """(H, W, 3) uint8 from (H, W, 3) or (3, H, W), uint8 or float in [0, 1]."""
    img = np.asarray(image)
    if img.ndim != 3 or 3 not in (img.shape[0], img.shape[-1]):
        raise InputError(
            f"{key!r}: expected an (H, W, 3) or (3, H, W) image, got shape {img.shape}"
        )
    if img.shape[-1] != 3:  # channels first (openpi's CHW case)
        img = np.transpose(img, (1, 2, 0))
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    if np.issubdtype(img.dtype, np.floating):
        lo, hi = (float(img.min()), float(img.max())) if img.size else (0.0, 0.0)
        if not np.isfinite(lo + hi) or lo < -1e-3 or hi > 1 + 1e-3:
            raise InputError(f"{key!r}: a float image must lie in [0, 1], got [{lo:.3g}, {hi:.3g}]")
        return np.clip(np.rint(img.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)
    raise InputError(f"{key!r}: image dtype must be uint8 or float in [0, 1], got {img.dtype}")


def to_text(value: Any, key: str) -> str:
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError as e:
            raise InputError(f"{key!r}: bytes that are not UTF-8 text ({e})") from e
    if isinstance(value, (str, np.str_)):
        return str(value)
    raise InputError(
        f"{key!r}: expected the task instruction as str or bytes, got {type(value).__name__}"
    )


def to_seed(value: Any, key: str = SEED_KEY) -> int | None:
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{key!r} must be an integer, got {type(value).__name__}")
    return int(value)


# ---------------------------------------------------------------------------- openpi mapping
def _default_images() -> dict[str, tuple[str, ...]]:
    client = {
        layout.IMAGE_KEYS[0]: wire_keys.OPENPI_IMAGE_LEFT,
        layout.IMAGE_KEYS[1]: wire_keys.OPENPI_IMAGE_RIGHT,
    }
    return {policy_key: (client[policy_key], policy_key) for policy_key in layout.IMAGE_KEYS}


@dataclass
class InputMapping:
    """policy input -> the client keys that may carry it (first present wins)."""

    images: dict[str, tuple[str, ...]] = field(default_factory=_default_images)
    state: tuple[str, ...] = (wire_keys.OPENPI_STATE, layout.STATE_KEY)
    task: tuple[str, ...] = (wire_keys.OPENPI_PROMPT, TASK_KEY)
    seed: tuple[str, ...] = (SEED_KEY,)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.images) - set(layout.IMAGE_KEYS))
        if unknown or set(self.images) != set(layout.IMAGE_KEYS):
            raise ValueError(
                f"input mapping 'images' must map exactly {list(layout.IMAGE_KEYS)}; got "
                f"{sorted(self.images)}"
            )
        self.images = {k: _key_tuple(v, f"images.{k}") for k, v in self.images.items()}
        self.state = _key_tuple(self.state, "state")
        self.task = _key_tuple(self.task, "task")
        self.seed = _key_tuple(self.seed, "seed")

    @classmethod
    def from_dict(cls, spec: dict, where: str = "input mapping") -> InputMapping:
        allowed = {f.name for f in fields(cls)}
        unknown = sorted(set(spec) - allowed)
        if unknown:
            raise ValueError(
                f"{where}: unknown field(s) {unknown}; expected some of {sorted(allowed)}"
            )
        images = {**_default_images(), **(spec.get("images") or {})}
        try:
            return cls(**{**spec, "images": images})
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None

    @classmethod
    def from_file(cls, path: str | Path) -> InputMapping:
        path = Path(path)
        try:
            spec = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: cannot read the input mapping ({e})") from None
        if not isinstance(spec, dict):
            raise TypeError(f"{path}: the input mapping must be a JSON object")
        return cls.from_dict(spec, where=str(path))

    def to_dict(self) -> dict:
        return {
            "images": {k: list(v) for k, v in self.images.items()},
            "state": list(self.state),
            "task": list(self.task),
            "seed": list(self.seed),
        }

    @staticmethod
    def _pick(
        obs: dict, keys: tuple[str, ...], what: str, required: bool = True
    ) -> tuple[str, Any]:
        for k in keys:
            if k in obs:
                return k, obs[k]
        if required:
            raise InputError(f"observation is missing {what}: none of {list(keys)} is present")
        return "", None

    def apply(self, obs: Any) -> tuple[dict, int | None]:
        """(canonical observation, seed or None) from a client's observation map."""
        if not isinstance(obs, dict):
            raise InputError(f"an observation must be a map, got {type(obs).__name__}")
        out: dict[str, Any] = {}
        for policy_key, keys in self.images.items():
            k, img = self._pick(obs, keys, f"the image {policy_key!r}")
            out[policy_key] = to_hwc_uint8(img, k)
        k, state = self._pick(obs, self.state, f"the state {layout.STATE_KEY!r}")
        state = np.asarray(state)
        if not (np.issubdtype(state.dtype, np.floating) or np.issubdtype(state.dtype, np.integer)):
            raise InputError(f"{k!r}: the state must be numeric, got dtype {state.dtype}")
        out[layout.STATE_KEY] = state.astype(np.float32, copy=False)
        k, task = self._pick(obs, self.task, "the task instruction")
        out[TASK_KEY] = to_text(task, k)
        k, seed = self._pick(obs, self.seed, "seed", required=False)
        return out, to_seed(seed, k or SEED_KEY)


def _key_tuple(value: Any, what: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = (value,)
    value = tuple(value)
    if not value or not all(isinstance(v, str) and v for v in value):
        raise ValueError(f"input mapping {what!r}: expected a key or a list of keys, got {value!r}")
    return value


# ---------------------------------------------------------------------------- Isaac-GR00T layout
# GR00T modality keys are the layout table's `gr00t_key` (the client's keys module spells the
# same keys for robots without this package; a test keeps them equal)
_GR00T_VIDEO_TO_POLICY = dict(zip(wire_keys.GR00T_VIDEO_KEYS, layout.IMAGE_KEYS, strict=True))


def _gr00t_parts(obs: dict) -> tuple[dict, dict, Any, bool]:
    """(video, state, language value, flat?) of a nested or flat GR00T observation."""
    if isinstance(obs.get("video"), dict) and isinstance(obs.get("state"), dict):
        language = obs.get("language")
        if not isinstance(language, dict) or wire_keys.GR00T_LANGUAGE_KEY not in language:
            raise InputError(
                f"observation['language'] must hold {wire_keys.GR00T_LANGUAGE_KEY!r} ([[str]] per batch item)"
            )
        return obs["video"], obs["state"], language[wire_keys.GR00T_LANGUAGE_KEY], False
    video = {k[6:]: v for k, v in obs.items() if isinstance(k, str) and k.startswith("video.")}
    state = {k[6:]: v for k, v in obs.items() if isinstance(k, str) and k.startswith("state.")}
    if not video and not state:
        raise InputError(
            "not an Isaac-GR00T observation: expected 'video'/'state'/'language' maps or flat "
            "'video.<key>'/'state.<key>' keys"
        )
    if wire_keys.GR00T_LANGUAGE_KEY not in obs:
        raise InputError(
            f"observation is missing {wire_keys.GR00T_LANGUAGE_KEY!r} ([str] per batch item)"
        )
    return video, state, obs[wire_keys.GR00T_LANGUAGE_KEY], True


def _current_frames(value: Any, key: str, image: bool, flat: bool) -> tuple[np.ndarray, bool]:
    """((B, ...) current-step values, whether the client batched them) from (B, T, ...). Flat
    requests may also be unbatched (T, ...) (Isaac-GR00T N1.5's service); one value (...) is a
    batch of one."""
    arr = np.asarray(value)
    full, single = (5, 3) if image else (3, 1)
    if arr.ndim == full:
        return arr[:, -1], True
    if arr.ndim == full - 1 and flat:
        return arr[-1][None], False
    if arr.ndim == single:
        return arr[None], not flat
    want = "(B, T, H, W, 3)" if image else "(B, T, D)"
    if flat:
        want += " or (T, H, W, 3)" if image else " or (T, D)"
    raise InputError(f"{key!r}: expected {want}, got shape {arr.shape}")


def _texts(value: Any, batch: int, key: str) -> list[str]:
    if isinstance(value, (str, bytes)):
        value = [value]
    if not isinstance(value, (list, tuple)) or len(value) != batch:
        raise InputError(
            f"{key!r}: expected {batch} instruction(s) (one per batch item), got {value!r}"[:200]
        )
    out = []
    for item in value:
        if isinstance(item, (list, tuple)):  # nested layout: [[str]] (batch, time)
            if len(item) != 1:
                raise InputError(
                    f"{key!r}: expected one instruction per batch item, got {item!r}"[:200]
                )
            item = item[0]
        out.append(to_text(item, key))
    return out


def gr00t_observations(obs: Any) -> tuple[list[dict], bool, bool]:
    """(canonical observations, one per batch item; whether the request used flat keys; whether
    it was batched)."""
    if not isinstance(obs, dict):
        raise InputError(f"'observation' must be a map, got {type(obs).__name__}")
    video, state, language, flat = _gr00t_parts(obs)
    prefix = ("video.", "state.") if flat else ("video/", "state/")
    images, batched_keys = {}, []
    for vkey, policy_key in _GR00T_VIDEO_TO_POLICY.items():
        if vkey not in video:
            raise InputError(f"observation is missing video key {prefix[0] + vkey!r}")
        frames, batched = _current_frames(video[vkey], prefix[0] + vkey, True, flat)
        batched_keys.append(batched)
        images[policy_key] = [to_hwc_uint8(f, prefix[0] + vkey) for f in frames]
    parts = []
    for skey, dim in ((c.gr00t_key, c.dim) for c in layout.DEXROAM.state):
        if skey not in state:
            raise InputError(
                f"observation is missing state key {prefix[1] + skey!r} ({dim} values)"
            )
        part, batched = _current_frames(state[skey], prefix[1] + skey, False, flat)
        batched_keys.append(batched)
        if part.shape[-1] != dim:
            raise InputError(
                f"{prefix[1] + skey!r}: expected {dim} values per step, got {part.shape[-1]}"
            )
        parts.append(part.astype(np.float32))
    batch = len(parts[0])
    if any(len(p) != batch for p in parts) or any(len(v) != batch for v in images.values()):
        raise InputError("video and state keys disagree on the batch size")
    if len(set(batched_keys)) > 1:
        raise InputError("some video/state values have a batch dimension and others do not")
    states = np.concatenate(parts, axis=-1)
    tasks = _texts(language, batch, wire_keys.GR00T_LANGUAGE_KEY)
    return (
        [
            {
                **{k: v[b] for k, v in images.items()},
                layout.STATE_KEY: states[b],
                TASK_KEY: tasks[b],
            }
            for b in range(batch)
        ],
        flat,
        batched_keys[0],
    )


def gr00t_actions(actions: np.ndarray, flat: bool, batched: bool = True) -> dict[str, np.ndarray]:
    """(B, H, 56) chunks -> {action key: (B, H, D) float32} ("action.<key>" for flat requests;
    (H, D) for an unbatched request)."""
    out = {}
    for akey, sl in ((c.gr00t_key, c.slice) for c in layout.DEXROAM.action):
        part = actions[..., sl] if batched else actions[0, ..., sl]
        out[f"action.{akey}" if flat else akey] = np.ascontiguousarray(part, dtype=np.float32)
    return out


def _modality(
    delta_indices: list[int], keys: list[str], action_configs: list | None = None
) -> dict:
    # Isaac-GR00T's client rebuilds a `ModalityConfig(**as_json)` from this map
    return {
        "__ModalityConfig__": True,
        "as_json": {
            "delta_indices": delta_indices,
            "modality_keys": keys,
            "sin_cos_embedding_keys": None,
            "mean_std_embedding_keys": None,
            "action_configs": action_configs,
        },
    }


def gr00t_modality_config_n15(horizon: int) -> dict:
    """The same config as Isaac-GR00T N1.5's service sends it (`ModalityConfig` as JSON text,
    prefixed modality keys)."""

    def config(delta_indices: list[int], keys: list[str]) -> dict:
        as_json = json.dumps({"delta_indices": delta_indices, "modality_keys": keys})
        return {"__ModalityConfig_class__": True, "as_json": as_json}

    return {
        "video": config([0], [f"video.{k}" for k in wire_keys.GR00T_VIDEO_KEYS]),
        "state": config([0], [f"state.{c.gr00t_key}" for c in layout.DEXROAM.state]),
        "action": config(
            list(range(horizon)), [f"action.{c.gr00t_key}" for c in layout.DEXROAM.action]
        ),
        "language": config([0], [wire_keys.GR00T_LANGUAGE_KEY]),
    }


def gr00t_modality_config(horizon: int, space: ActionSpace) -> dict:
    """The DexRoam modality config as Isaac-GR00T's `get_modality_config` endpoint returns it."""
    action_configs = []
    for comp in space.layout.action:
        relative = space.is_relative(comp.name)
        action_configs.append(
            {
                "rep": "DELTA"
                if relative
                else "ABSOLUTE",  # enum names, as GR00T's decoder reads them
                "type": "EEF" if comp.kind == "pose9" else "NON_EEF",
                "format": "XYZ_ROT6D" if comp.kind == "pose9" else "DEFAULT",
                "state_key": None,
            }
        )
    return {
        "video": _modality([0], list(wire_keys.GR00T_VIDEO_KEYS)),
        "state": _modality([0], [c.gr00t_key for c in space.layout.state]),
        "action": _modality(
            list(range(horizon)), [c.gr00t_key for c in space.layout.action], action_configs
        ),
        "language": _modality([0], [wire_keys.GR00T_LANGUAGE_KEY]),
    }
