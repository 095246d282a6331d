"""The one policy runtime: `load_policy(dir)` -> observation -> batch -> chunk -> absolute commands.

Used alike by the servers (`dexroam_train.deploy`), the offline and closed-loop evaluations
(`dexroam_train.eval`) and the export's load-and-infer check, so what is evaluated and checked is
what a robot runs. It lives with the policies (below evaluation and deployment in the layers):
loading a trained policy and decoding its chunks is what both of them need.

`load_policy` reads an export bundle (manifest verified, action mode as recorded in bundle.json)
or a plain LeRobot `pretrained_model/` directory (a training checkpoint: the action mode is its
config.json's `action_mode` field). It imports torch, safetensors, LeRobot's policy/processor
classes, `dexroam_train.policies` and `dexroam_train.core`: never Hydra nor the training or
deployment code (a test checks `sys.modules` in a fresh interpreter).
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.policies.bundle import (
    ACTION_LAYOUT,
    BUNDLE_FORMAT,
    BUNDLE_META,
    BUNDLED_TOKENIZER,
    CONFIG,
    PREPROCESSOR,
    WEIGHTS,
    BundleError,
    read_bundle_meta,
    verify_manifest,
)

logger = logging.getLogger(__name__)

ROT6D_TOLERANCE = 0.05  # |norm - 1| and |row0 . row1| of a state's rot6d rows
INFERENCE_DTYPES = ("float32", "bfloat16")  # load_policy(dtype=...): torch dtype names
TOKENIZER_FIELDS = ("tokenizer_path", "tokenizer_name")
TASK_KEY = "task"


class DeployedPolicy:
    """A loaded policy: `infer(observation) -> {"actions": (H, 56), "commands": {...}}`.

    The observation is the canonical one (`layout.IMAGE_KEYS` as (H, W, 3) uint8 RGB,
    `layout.STATE_KEY` (53,), "task" str); `dexroam_train.deploy.inputs` maps what clients send
    to it. `predict_batch` is the batched step (a LeRobot batch in, (B, H, 56) out) that offline
    evaluation runs on dataset batches.
    """

    def __init__(
        self,
        directory: Path,
        policy: Any,
        preprocessor: Any,
        postprocessor: Any,
        meta: dict,
        device: str,
        action_mode: str,
    ):
        self.directory = directory
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.meta = meta
        self.device = device
        self.space = ActionSpace.parse(action_mode, where=f"{directory}: action_mode")
        self.is_bundle = (directory / BUNDLE_META).is_file()
        layout_file = directory / ACTION_LAYOUT
        self.action_layout = (
            json.loads(layout_file.read_text()) if layout_file.is_file() else self.space.describe()
        )
        self._warned_sizes: set[tuple[int, ...]] = set()

    @property
    def action_mode(self) -> str:
        return self.space.mode

    @property
    def horizon(self) -> int | None:
        return self.meta.get("horizon")

    @property
    def metadata(self) -> dict:
        """What a server tells its clients on connect."""
        return {
            "policy_type": self.meta["policy_type"],
            "horizon": self.horizon,
            "state_dim": layout.STATE_DIM,
            "action_dim": layout.ACTION_DIM,
            "image_keys": list(layout.IMAGE_KEYS),
            "input_features": self.meta.get("input_features", {}),
            "action_mode": self.action_mode,
            "action_layout": self.action_layout,
            "n_parameters": self.meta.get("n_parameters"),
            "bundle_format": f"{BUNDLE_FORMAT}/{self.meta.get('version')}",
        }

    def reset(self) -> None:
        self.policy.reset()

    # -- observation checks
    def validate(self, observation: dict) -> None:
        """Refuse what would give meaningless actions; every error names the key."""
        if not isinstance(observation, dict):
            raise TypeError(f"observation must be a dict, got {type(observation).__name__}")
        for key in layout.IMAGE_KEYS:
            if key not in observation:
                raise KeyError(f"observation is missing {key!r} (an (H, W, 3) uint8 RGB image)")
            img = np.asarray(observation[key])
            if img.ndim != 3 or img.shape[-1] != 3 or img.dtype != np.uint8:
                raise ValueError(
                    f"observation[{key!r}]: expected (H, W, 3) uint8, got {img.shape} {img.dtype}"
                )
        if layout.STATE_KEY not in observation:
            raise KeyError(f"observation is missing {layout.STATE_KEY!r} ({layout.STATE_DIM},)")
        state = np.asarray(observation[layout.STATE_KEY])
        if state.shape != (layout.STATE_DIM,):
            raise ValueError(
                f"observation[{layout.STATE_KEY!r}]: expected shape ({layout.STATE_DIM},), "
                f"got {state.shape}"
            )
        if not np.all(np.isfinite(state)):
            raise ValueError(
                f"observation[{layout.STATE_KEY!r}]: non-finite values at "
                f"{np.flatnonzero(~np.isfinite(state)).tolist()}"
            )
        task = observation.get(TASK_KEY)
        if not isinstance(task, str) or not task.strip():
            got = "missing" if task is None else f"{type(task).__name__} {task!r}"[:80]
            raise ValueError(
                f"observation['task'] must be the task instruction (a non-empty str), got {got}"
            )
        self._check_rot6d(state)
        self._check_image_size(observation)

    @staticmethod
    def _check_rot6d(state: np.ndarray) -> None:
        for name in layout.POSE_COMPONENTS:  # rot6d = two rows of a rotation: unit, orthogonal
            sl = layout.state_slice(name)
            r = state[sl][3:9].astype(np.float64).reshape(2, 3)
            n0, n1, dot = np.linalg.norm(r[0]), np.linalg.norm(r[1]), float(r[0] @ r[1])
            if max(abs(n0 - 1), abs(n1 - 1), abs(dot)) > ROT6D_TOLERANCE:
                raise ValueError(
                    f"observation[{layout.STATE_KEY!r}][{sl.start}:{sl.stop}] ({name}): the rot6d "
                    f"part [{sl.start + 3}:{sl.stop}] is not two orthonormal rotation rows (norms "
                    f"{n0:.3f}, {n1:.3f}, dot {dot:.3f})"
                )

    def _check_image_size(self, observation: dict) -> None:
        """Other camera sizes are letterboxed by the policy, but they shift its inputs from what it
        was trained on: say so once per size."""
        for key in layout.IMAGE_KEYS:
            trained = (self.meta.get("input_features", {}).get(key) or [])[-2:]
            got = list(np.asarray(observation[key]).shape[:2])
            if len(trained) == 2 and got != list(trained) and tuple(got) not in self._warned_sizes:
                self._warned_sizes.add(tuple(got))
                logger.warning(
                    "%s is %dx%d, the policy was trained on %dx%d (letterboxed, but the inputs "
                    "differ from training)",
                    key,
                    got[1],
                    got[0],
                    trained[1],
                    trained[0],
                )

    # -- inference
    def to_batch(self, observation: dict) -> dict:
        """LeRobot batch of one: images (1, 3, H, W) float in [0, 1], state (1, 53), task [str]."""
        import torch

        batch: dict[str, Any] = {}
        for key in layout.IMAGE_KEYS:
            img = torch.from_numpy(np.ascontiguousarray(observation[key]))
            batch[key] = img.permute(2, 0, 1).float().div(255.0).unsqueeze(0)
        batch[layout.STATE_KEY] = torch.as_tensor(
            np.asarray(observation[layout.STATE_KEY], dtype=np.float32)
        ).unsqueeze(0)
        batch[TASK_KEY] = [observation[TASK_KEY]]
        # A deployed policy drives the robot: its embodiment / normalization source is "robot".
        batch[layout.SOURCE_ID_KEY] = torch.tensor([layout.source_id("robot")], dtype=torch.long)
        return batch

    def predict_batch(self, batch: dict, seed: int | None = None) -> np.ndarray:
        """(B, H, 56) float32 unnormalized chunks for a LeRobot batch (preprocessor -> sampling ->
        postprocessor). `seed` fixes the flow-matching noise (torch's global RNG)."""
        import torch

        with torch.inference_mode():
            batch = self.preprocessor(dict(batch))
            if seed is not None:
                torch.manual_seed(seed)
            chunk = self.postprocessor(self.policy.predict_action_chunk(batch))
        chunk = chunk.detach().float().cpu().numpy()
        return chunk if chunk.ndim == 3 else chunk[None]

    def predict_chunk(self, observation: dict, seed: int | None = None) -> np.ndarray:
        """(H, 56) float32 unnormalized actions for one checked observation."""
        self.validate(observation)
        return self.predict_batch(self.to_batch(observation), seed=seed)[0]

    def decode(self, actions: np.ndarray, state: np.ndarray) -> dict:
        """Absolute commands (`ActionSpace.decode`, joints clipped to the limits) as a dict."""
        return self.space.decode(actions, np.asarray(state, dtype=np.float64)).to_dict()

    def infer(self, observation: dict, seed: int | None = None) -> dict:
        actions = self.predict_chunk(observation, seed=seed).astype(np.float32)
        return {"actions": actions, "commands": self.decode(actions, observation[layout.STATE_KEY])}

    def dummy_observation(self, height: int | None = None, width: int | None = None) -> dict:
        """A valid observation (grey images, a neutral state) for checks and warm-up."""
        from dexroam_train.core import geometry as geo

        shape = self.meta.get("input_features", {}).get(layout.IMAGE_KEYS[0]) or [3, 48, 64]
        h = height or int(shape[-2])
        w = width or int(shape[-1])
        state = np.zeros(layout.STATE_DIM, dtype=np.float32)
        for name in layout.POSE_COMPONENTS:
            state[layout.state_slice(name)] = geo.matrix_to_pose9(np.eye(4))
        obs: dict[str, Any] = {
            k: np.full((h, w, 3), 127, dtype=np.uint8) for k in layout.IMAGE_KEYS
        }
        obs[layout.STATE_KEY] = state
        obs[TASK_KEY] = "warm-up"
        return obs


def horizon_of(policy_cfg: dict) -> int | None:
    """The action chunk of a policy config.json: its `chunk_size` (LeRobot's field, the one owner)."""
    value = policy_cfg.get("chunk_size")
    return int(value) if isinstance(value, int) else None


def feature_shapes(policy_cfg: dict, which: str) -> dict[str, list[int]]:
    feats = policy_cfg.get(which) or {}
    return {k: list(v.get("shape", [])) for k, v in feats.items() if isinstance(v, dict)}


def policy_directory(path: str | Path) -> Path:
    """The directory holding config.json + model.safetensors: a bundle, a `pretrained_model/`
    dir or a `checkpoints/<step>/` dir."""
    directory = Path(path).expanduser().resolve()
    if not directory.exists():
        raise BundleError(f"{directory} does not exist")
    for cand in (directory, directory / "pretrained_model"):
        if (cand / CONFIG).is_file() and (
            (cand / WEIGHTS).is_file() or (cand / BUNDLE_META).is_file()
        ):
            return cand
    raise BundleError(
        f"{directory}: not an export bundle nor a LeRobot pretrained_model/ directory "
        f"(no {BUNDLE_META}, no {CONFIG} + {WEIGHTS})"
    )


# Policy-config fields of earlier dexroam-train versions: refused by name (LeRobot's parser would
# only say "unknown field"), not read.
REMOVED_CONFIG_FIELDS = {"horizon": "GR00T's alias of chunk_size was removed; chunk_size owns it"}


def refuse_removed_fields(cfg: dict, where: Path) -> None:
    for name, why in REMOVED_CONFIG_FIELDS.items():
        if name in cfg:
            raise BundleError(
                f"{where}: field {name!r} of an earlier dexroam-train ({why}); "
                "re-export or retrain with this version"
            )


def _checkpoint_meta(directory: Path) -> dict:
    """bundle.json-like fields of a plain checkpoint, from its config.json."""
    try:
        cfg = json.loads((directory / CONFIG).read_text())
    except json.JSONDecodeError as e:
        raise BundleError(f"{directory / CONFIG}: not valid JSON ({e})") from e
    refuse_removed_fields(cfg, directory / CONFIG)
    if not cfg.get("type"):
        raise BundleError(
            f"{directory / CONFIG}: field 'type' missing (not a LeRobot PreTrainedConfig)"
        )
    return {
        "policy_type": cfg["type"],
        "horizon": horizon_of(cfg),
        "input_features": feature_shapes(cfg, "input_features"),
        "output_features": feature_shapes(cfg, "output_features"),
        "policy_config": cfg,
    }


def _recorded_action_mode(directory: Path, expected: str | None) -> str:
    """The policy config's `action_mode` (config.json of a checkpoint or a bundle: the one
    record); `expected`, when given, must equal it."""
    where = directory / CONFIG
    try:
        recorded = json.loads(where.read_text()).get("action_mode")
    except json.JSONDecodeError as e:
        raise BundleError(f"{where}: not valid JSON ({e})") from e
    if recorded is None:
        raise BundleError(
            f"{where}: no field 'action_mode' (written by an earlier dexroam-train: the policy "
            "config records it since the action space got its one owner; retrain with this "
            "version)"
        )
    try:
        recorded = ActionSpace.parse(recorded, where=str(where)).mode
        if expected is not None:
            expected = ActionSpace.parse(expected, where="load_policy(action_mode)").mode
    except ValueError as exc:
        raise BundleError(str(exc)) from None
    if expected is not None and expected != recorded:
        kind = "bundle" if (directory / BUNDLE_META).is_file() else "checkpoint"
        raise BundleError(f"{where}: the {kind} records action_mode {recorded!r}, not {expected!r}")
    return recorded


def load_policy(
    path: str | Path,
    device: str | None = None,
    verify: bool = True,
    compile_backend: str | None = None,
    dtype: str | None = None,
    action_mode: str | None = None,
) -> DeployedPolicy:
    """Load an export bundle or a plain `pretrained_model/` checkpoint (no Hydra, no training code).

    verify: check the bundle's manifest (sha256 and size of every file, nothing added).
    compile_backend: None runs eager; "inductor" torch.compiles the policy's repeated sampling
    step (CUDA graphs on a GPU: the per-op launch cost bounds batch-1 latency there); the first
    inference then pays the compile time, so warm up before serving.
    dtype: None keeps the trained dtypes; "bfloat16" casts the weights for GPU serving (pi0.5
    keeps its norms float32), "float32" for exact CPU inference.
    action_mode: how the decoder reads the arm/torso slots. A checkpoint and a bundle record it
    once, in config.json (the policy config's `action_mode` field); an explicit value is only
    checked against it, and a directory without the record is refused (it was not written by
    this version's trainer)."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig

    from dexroam_train.policies.common.processing import load_pre_post_processors
    from dexroam_train.policies.factory import get_policy_class, get_processor_factory

    if dtype is not None and dtype not in INFERENCE_DTYPES:
        raise BundleError(f"dtype {dtype!r}: expected one of {list(INFERENCE_DTYPES)}")
    directory = policy_directory(path)
    if (directory / BUNDLE_META).is_file():
        meta = read_bundle_meta(directory)
        if verify:
            verify_manifest(directory)
        refuse_removed_fields(json.loads((directory / CONFIG).read_text()), directory / CONFIG)
    else:
        meta = _checkpoint_meta(directory)
    action_mode = _recorded_action_mode(directory, action_mode)
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")

    # Importing the policy's modeling and processor modules registers its config class and its
    # processor steps with LeRobot's registries (needed to parse config.json and the pipelines).
    policy_cls = get_policy_class(meta["policy_type"])
    get_processor_factory(meta["policy_type"])
    config = PreTrainedConfig.from_pretrained(directory)
    config.device = device
    if compile_backend is not None:
        config.compile_sampling, config.compile_backend = True, compile_backend
    tokenizer_dir = str(directory / BUNDLED_TOKENIZER)
    for f in TOKENIZER_FIELDS:
        if getattr(config, f, None) == BUNDLED_TOKENIZER:
            setattr(config, f, tokenizer_dir)
    # LeRobot's from_pretrained print()s "Loading weights from local directory"; keep stdout for
    # the caller's own output (a loading failure still raises)
    with contextlib.redirect_stdout(io.StringIO()):
        policy = policy_cls.from_pretrained(directory, config=config)
    if dtype is not None:
        policy.to_inference_dtype(getattr(torch, dtype))
    policy.eval()

    # Move tensors to the device in the input pipeline if it has LeRobot's device step, and
    # point tokenizer steps at the bundle's own tokenizer copy.
    spec = json.loads((directory / PREPROCESSOR).read_text())
    overrides: dict[str, dict] = {}
    for step in spec.get("steps", []):
        key = step.get("registry_name")
        if key is None:
            continue
        if key == "device_processor":
            overrides.setdefault(key, {})["device"] = device
        for f in TOKENIZER_FIELDS:
            if (step.get("config") or {}).get(f) == BUNDLED_TOKENIZER:
                overrides.setdefault(key, {})[f] = tokenizer_dir
    pre, post = load_pre_post_processors(directory, overrides=overrides)
    return DeployedPolicy(directory, policy, pre, post, meta, device, action_mode)


def load_bundle(
    path: str | Path,
    device: str | None = None,
    verify: bool = True,
    compile_backend: str | None = None,
    dtype: str | None = None,
) -> DeployedPolicy:
    """`load_policy` restricted to export bundles (a directory without bundle.json is refused)."""
    directory = Path(path).expanduser().resolve()
    read_bundle_meta(directory)  # BundleError "not an export bundle" before anything heavy
    return load_policy(
        directory, device=device, verify=verify, compile_backend=compile_backend, dtype=dtype
    )
