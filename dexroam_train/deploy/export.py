"""Training checkpoint -> deployment bundle (`export_bundle`; the command line is
`python -m dexroam_train.export <checkpoint> <out>`).

A bundle is one directory that a robot computer loads with
`dexroam_train.policies.runtime.load_policy` (torch, safetensors, LeRobot's policy/processor
classes, `dexroam_train.{core, policies}`): no Hydra, no training or deployment code. It is also a valid LeRobot
`pretrained_model` directory, so stock `PreTrainedPolicy.from_pretrained(bundle)` works too.

    <bundle>/
      model.safetensors, config.json          policy weights and PreTrainedConfig (as trained, minus
                                              pretrained-init paths; tokenizer -> tokenizer/)
      tokenizer/                              the local tokenizer directory, when one was named
      policy_preprocessor.json, policy_postprocessor.json, *_step_*.safetensors
                                              processor pipelines with their normalization state
      (any other file of the checkpoint's pretrained_model/, e.g. tokenizer files)
      normalization_stats.json                the normalization tensors, human-readable
      action_layout.json                      the layout in the policy's action mode (readable;
                                              config.json's action_mode field is the record)
      train_config.json                       the training config, when the checkpoint has one
      bundle.json                             what load_policy reads first (type, horizon, ...)
      README.md                               model card (templates/model_card.md)
      manifest.json                           sha256 and size of every other file

The bundle is written to a temporary sibling directory, checked (loaded and run once on a
dummy observation by the same runtime the servers use) and only then renamed into place.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.policies.bundle import (
    ACTION_LAYOUT,
    BUNDLE_FORMAT,
    BUNDLE_META,
    BUNDLE_VERSION,
    BUNDLED_TOKENIZER,
    CONFIG,
    POSTPROCESSOR,
    PREPROCESSOR,
    WEIGHTS,
    BundleError,
    write_manifest,
)
from dexroam_train.deploy.model_card import model_card
from dexroam_train.policies.runtime import feature_shapes, horizon_of
from dexroam_train.deploy.training_record import (
    LEROBOT_TRAIN_CONFIG,
    TrainingRecord,
    read_training_record,
)

logger = logging.getLogger(__name__)


def find_pretrained_dir(checkpoint: str | Path) -> Path:
    """Accept a `pretrained_model/` dir, a `checkpoints/<step>/` dir, a `checkpoints/` dir or a
    run dir; return the `pretrained_model/` directory (newest step; `last` if present)."""
    path = Path(checkpoint).expanduser()
    if not path.exists():
        raise BundleError(f"checkpoint {path} does not exist")
    if (path / CONFIG).is_file() and (path / WEIGHTS).is_file():
        return path
    if (path / "pretrained_model").is_dir():
        return find_pretrained_dir(path / "pretrained_model")
    steps_dir = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    if (steps_dir / "last").exists():
        return find_pretrained_dir((steps_dir / "last").resolve())  # the real step, for provenance
    steps = sorted(
        (
            p
            for p in steps_dir.iterdir()
            if p.is_dir() and p.name.isdigit() and (p / "pretrained_model").is_dir()
        ),
        key=lambda p: int(p.name),
    )
    if steps:
        return find_pretrained_dir(steps[-1])
    raise BundleError(
        f"{path}: no {CONFIG} + {WEIGHTS} found (expected a LeRobot pretrained_model/ directory, "
        f"checkpoints/<step>/ or a run directory with checkpoints/)"
    )


def find_train_config(pretrained: Path) -> TrainingRecord | None:
    """The training config saved in the checkpoint's pretrained_model/ directory (dexroam-train's
    typed train_config.yaml, else stock lerobot-train's train_config.json). One that cannot be
    read costs the model card its training lines (a warning naming the file and key), not the
    export: the weights, processors and config.json are what the robot runs."""
    try:
        return read_training_record(pretrained)
    except ValueError as exc:
        logger.warning("%s; the model card will not describe the training", exc)
        return None


def recorded_action_mode(policy_cfg: dict, where: Path) -> str:
    """The action mode a policy decodes with: its config.json's typed `action_mode` field, the
    one record of a checkpoint (the trainer sets it from the datasets' recorded mode)."""
    if "action_mode" not in policy_cfg:
        raise BundleError(
            f"{where}: no field 'action_mode' (a checkpoint of an earlier dexroam-train, or not "
            "one of this project's policy types); retrain with this version"
        )
    try:
        return ActionSpace.parse(policy_cfg["action_mode"], where=str(where)).mode
    except ValueError as exc:
        raise BundleError(str(exc)) from None


def _processor_stats(directory: Path) -> dict:
    """{processor file: {state file: {tensor name: list}}} from the saved pipelines' state."""
    from safetensors.numpy import load_file

    out: dict = {}
    for name in (PREPROCESSOR, POSTPROCESSOR):
        spec = directory / name
        if not spec.is_file():
            continue
        entries = {}
        for i, step in enumerate(json.loads(spec.read_text()).get("steps", [])):
            state_file = step.get("state_file")
            if state_file:
                tensors = load_file(str(directory / state_file))
                entries[f"{i}:{step.get('registry_name', step.get('class', '?'))}"] = {
                    "state_file": state_file,
                    "tensors": {k: np.asarray(v).tolist() for k, v in sorted(tensors.items())},
                }
        out[name] = entries
    return out


def _count_parameters(weights: Path) -> int:
    from safetensors import safe_open

    n = 0
    with safe_open(str(weights), framework="np") as f:
        for k in f.keys():  # noqa: SIM118  (safe_open is not iterable)
            n += int(np.prod(f.get_slice(k).get_shape()))
    return n


# Config fields that only matter when a policy is *built for training* (pretrained init from
# local directories): the bundle's weights already contain the result, and those directories do
# not exist on a robot, so the bundle's config.json drops them.
INIT_ONLY_FIELDS = ("pretrained_weights_path", "pretrained_vlm_path", "pretrained_groot_path")
# Fields naming a local tokenizer directory: copied into <bundle>/tokenizer/.
TOKENIZER_FIELDS = ("tokenizer_path", "tokenizer_name")


def _is_local_dir(value: Any) -> bool:
    return (
        isinstance(value, str)
        and bool(value)
        and not value.startswith("builtin:")
        and Path(value).is_dir()
    )


def make_self_contained(directory: Path) -> dict:
    """Rewrite the copied config/processor files so the bundle needs nothing outside itself.
    Returns {"file:field": original value} for bundle.json."""
    rewrites: dict[str, Any] = {}
    tokenizer_src: str | None = None

    def patch(entry: dict, where: str) -> None:
        nonlocal tokenizer_src
        for f in INIT_ONLY_FIELDS:
            if entry.get(f):
                rewrites[f"{where}:{f}"] = entry[f]
                entry[f] = None
        for f in TOKENIZER_FIELDS:
            if _is_local_dir(entry.get(f)):
                if (
                    tokenizer_src is not None
                    and Path(entry[f]).resolve() != Path(tokenizer_src).resolve()
                ):
                    raise BundleError(
                        f"{where}: {f} names a second tokenizer {entry[f]!r} "
                        f"(first {tokenizer_src!r})"
                    )
                tokenizer_src = entry[f]
                rewrites[f"{where}:{f}"] = entry[f]
                entry[f] = BUNDLED_TOKENIZER  # resolved against the bundle directory by load_bundle

    cfg = json.loads((directory / CONFIG).read_text())
    patch(cfg, CONFIG)
    (directory / CONFIG).write_text(json.dumps(cfg, indent=4))
    for name in (PREPROCESSOR, POSTPROCESSOR):
        spec = json.loads((directory / name).read_text())
        for i, step in enumerate(spec.get("steps", [])):
            if isinstance(step.get("config"), dict):
                patch(step["config"], f"{name}:steps[{i}]")
        (directory / name).write_text(json.dumps(spec, indent=2))
    if tokenizer_src is not None:
        shutil.copytree(tokenizer_src, directory / BUNDLED_TOKENIZER, dirs_exist_ok=True)
    return rewrites


@dataclass
class ExportSummary:
    bundle: Path
    policy_type: str
    horizon: int | None
    action_mode: str
    n_parameters: int
    files: dict = field(default_factory=dict)


def export_bundle(
    checkpoint: str | Path,
    out: str | Path,
    overwrite: bool = False,
    check: bool = True,
    check_device: str | None = None,
) -> ExportSummary:
    """Write the bundle for `checkpoint` to `out` (see the module docstring). `check` loads the
    written bundle and runs one dummy observation on `check_device` (default: cuda if
    available) before it is moved into place."""
    src = find_pretrained_dir(checkpoint)
    out = Path(out).expanduser().resolve()
    if out.exists() and not overwrite:
        raise BundleError(f"output {out} already exists (pass --overwrite to replace it)")
    policy_cfg = json.loads((src / CONFIG).read_text())
    policy_type = policy_cfg.get("type")
    if not policy_type:
        raise BundleError(f"{src / CONFIG}: no 'type' field (not a LeRobot PreTrainedConfig)")
    for required in (PREPROCESSOR, POSTPROCESSOR):
        if not (src / required).is_file():
            raise BundleError(
                f"{src}: missing {required} (the processors must be saved with the weights)"
            )
    try:
        n_parameters = _count_parameters(src / WEIGHTS)
    except Exception as e:  # safetensors raises its own error type
        raise BundleError(f"{src / WEIGHTS}: not a readable safetensors file ({e})") from e
    training = find_train_config(src)
    mode = recorded_action_mode(policy_cfg, src / CONFIG)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    tmp.chmod(0o755)  # mkdtemp makes it private; a bundle is read by the serving user too
    try:
        shutil.copytree(src, tmp, dirs_exist_ok=True, symlinks=False)
        rewrites = make_self_contained(tmp)
        if training is not None and not (tmp / LEROBOT_TRAIN_CONFIG).exists():
            config_json = json.dumps(training.config, indent=2, default=str)
            (tmp / LEROBOT_TRAIN_CONFIG).write_text(config_json)
        (tmp / "normalization_stats.json").write_text(json.dumps(_processor_stats(tmp), indent=1))
        action_layout = ActionSpace.parse(mode).describe()  # readable; config.json is the record
        (tmp / ACTION_LAYOUT).write_text(json.dumps(action_layout, indent=2))
        meta = {
            "format": BUNDLE_FORMAT,
            "version": BUNDLE_VERSION,
            "policy_type": policy_type,
            "horizon": horizon_of(policy_cfg),
            "state_dim": layout.STATE_DIM,
            "action_dim": layout.ACTION_DIM,
            "image_keys": list(layout.IMAGE_KEYS),
            "input_features": feature_shapes(policy_cfg, "input_features"),
            "output_features": feature_shapes(policy_cfg, "output_features"),
            "n_parameters": n_parameters,
            "source_checkpoint": str(src.resolve()),
            "train_config_file": str(training.path) if training else None,
            "trained_with": training.trainer if training else None,
            "bundled_tokenizer": (tmp / BUNDLED_TOKENIZER).is_dir(),
            "config_rewrites": rewrites,
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "dexroam_train_version": _package_version(),
        }
        (tmp / BUNDLE_META).write_text(json.dumps(meta, indent=2))
        (tmp / "README.md").write_text(model_card(meta, policy_cfg, training))
        manifest = write_manifest(tmp)
        if check:
            try:
                _check_bundle(tmp, check_device)
            except BundleError:
                raise
            except Exception as e:  # any load/infer failure means a bad bundle
                raise BundleError(
                    f"{src}: the exported bundle failed its load-and-infer check: "
                    f"{type(e).__name__}: {e}"
                ) from e
        trash = None
        if out.exists():
            trash = out.with_name(f".{out.name}.old-{os.getpid()}")
            out.rename(trash)
        tmp.rename(out)
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ExportSummary(
        out,
        policy_type,
        meta["horizon"],
        mode,
        meta["n_parameters"],
        manifest["files"],
    )


def _package_version() -> str:
    from dexroam_train import __version__

    return __version__


def _check_bundle(directory: Path, device: str | None = None) -> None:
    """Load the bundle as a robot would (the deployment runtime) and run one dummy observation."""
    from dexroam_train.policies.runtime import load_policy

    policy = load_policy(directory, device=device, verify=True)
    actions = policy.infer(policy.dummy_observation(), seed=0)["actions"]
    if actions.shape[-1] != layout.ACTION_DIM or not np.all(np.isfinite(actions)):
        raise BundleError(
            f"{directory}: check inference gave actions of shape {actions.shape} / non-finite"
        )
