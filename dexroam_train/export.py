"""Training checkpoint -> deployment bundle: `python -m dexroam_train.export <checkpoint> <out>`.

A bundle is one directory that a robot computer can load with torch, safetensors, LeRobot's
policy/processor classes and `dexroam_train.{policies, layout, geometry, action_decoder}` only:
no Hydra, no training code (`load_bundle`). It is also a valid LeRobot `pretrained_model`
directory, so stock `PreTrainedPolicy.from_pretrained(bundle)` works too.

    <bundle>/
      model.safetensors, config.json          policy weights and PreTrainedConfig (as trained, minus
                                              pretrained-init paths; tokenizer -> tokenizer/)
      tokenizer/                              the local tokenizer directory, when one was named
      policy_preprocessor.json, policy_postprocessor.json, *_step_*.safetensors
                                              processor pipelines with their normalization state
      (any other file of the checkpoint's pretrained_model/, e.g. tokenizer files)
      normalization_stats.json                the normalization tensors, human-readable
      action_layout.json                      layout.describe() + action_mode
      train_config.json                       the training config, when the checkpoint has one
      bundle.json                             what load_bundle reads first (type, horizon, ...)
      README.md                               model card
      manifest.json                           sha256 and size of every other file

The bundle is written to a temporary sibling directory, checked (loaded and run once on a
dummy observation) and only then renamed into place.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import hashlib
import io
import json
import logging
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexroam_train import layout
from dexroam_train.action_decoder import ACTION_MODES, ActionDecoder

logger = logging.getLogger(__name__)

BUNDLE_FORMAT = "dexroam-bundle"
BUNDLE_VERSION = 1
MANIFEST = "manifest.json"
BUNDLE_META = "bundle.json"
PREPROCESSOR = "policy_preprocessor.json"
POSTPROCESSOR = "policy_postprocessor.json"
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
_TRAIN_CONFIG_NAMES = ("train_config.json", "train_config.yaml")


ROT6D_TOLERANCE = 0.05  # |norm - 1| and |row0 . row1| of a state's rot6d rows
INFERENCE_DTYPES = ("float32", "bfloat16")  # load_bundle(dtype=...): torch dtype names


class BundleError(RuntimeError):
    """A checkpoint or bundle that cannot be exported / loaded; names the file."""


# ============================================================================ export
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


def _read_config_file(path: Path) -> dict | None:
    try:
        if path.suffix == ".json":
            data = json.loads(path.read_text())
        else:
            import yaml  # PyYAML: export-time only

            data = yaml.safe_load(path.read_text())
    except Exception as e:
        print(f"warning: could not read training config {path}: {e}", file=sys.stderr)
        return None
    return data if isinstance(data, dict) else None


def find_train_config(pretrained: Path) -> tuple[dict | None, Path | None]:
    """The training config saved with the checkpoint: LeRobot's train_config.json beside the
    weights, or a yaml/json config in the step dir, the run dir or its .hydra/ folder."""
    candidates: list[Path] = []
    for d in [
        pretrained,
        *list(pretrained.resolve().parents)[:3],
    ]:  # step dir, checkpoints/, run dir
        candidates += [d / n for n in _TRAIN_CONFIG_NAMES] + [d / ".hydra" / "config.yaml"]
    for c in candidates:
        if c.is_file():
            cfg = _read_config_file(c)
            if cfg is not None:
                return cfg, c
    return None, None


def _find_key(obj: Any, key: str) -> Any:
    """Depth-first search of nested dicts/lists for `key`."""
    if isinstance(obj, dict):
        if key in obj and not isinstance(obj[key], (dict, list)):
            return obj[key]
        for v in obj.values():
            found = _find_key(v, key)
            if found is not None:
                return found
    elif isinstance(obj, list):
        for v in obj:
            found = _find_key(v, key)
            if found is not None:
                return found
    return None


def _dataset_roots(train_cfg: dict | None) -> list[Path]:
    """Local dataset roots named in a training config (any `root`/`roots` entry)."""
    roots: list[Path] = []

    def walk(obj: Any) -> None:
        if isinstance(obj, dict):
            for k, v in obj.items():
                if k in ("root", "roots", "mixed_roots") and v:
                    for r in v if isinstance(v, list) else [v]:
                        if isinstance(r, str) and Path(r).is_dir():
                            roots.append(Path(r))
                else:
                    walk(v)
        elif isinstance(obj, list):
            for v in obj:
                walk(v)

    walk(train_cfg or {})
    return roots


def resolve_action_mode(
    explicit: str | None, policy_cfg: dict, train_cfg: dict | None, roots: list[Path]
) -> tuple[str, str]:
    """(action_mode, where it came from). Order: explicit, dataset meta, train config (the trainer
    records `data.action_mode`), policy config. Nothing recorded, or datasets that disagree, is an
    error unless the mode is given explicitly."""
    datasets: list[tuple[str, str]] = []
    for root in roots:
        for name in ("dexroam.json", "info.json", "modality.json"):
            meta = root / "meta" / name
            if meta.is_file():
                try:
                    mode = _find_key(json.loads(meta.read_text()), "action_mode")
                except (OSError, json.JSONDecodeError):
                    mode = None
                if mode:
                    datasets.append((mode, str(meta)))
                    break
    if len({m for m, _ in datasets}) > 1 and not explicit:
        detail = ", ".join(f"{m!r} in {w}" for m, w in datasets)
        raise BundleError(
            f"training datasets disagree on action_mode ({detail}); pass --action-mode"
        )
    found = [(explicit, "command line")] if explicit else []
    found += datasets
    for what, cfg in (("training config", train_cfg), ("policy config", policy_cfg)):
        mode = _find_key(cfg, "action_mode") if cfg else None
        if mode:
            found.append((mode, what))
    if not found:
        raise BundleError(
            "no action_mode is recorded for this checkpoint (its training datasets are not here and "
            "its configs do not name one): pass --action-mode relative|absolute; decoding absolute "
            "actions as relative would send the arms to wrong targets"
        )
    mode, origin = found[0]
    recorded = [(m, w) for m, w in found[1:] if m != mode]
    if explicit and recorded:
        logger.warning("--action-mode %s overrides %r recorded in %s", explicit, recorded[0][0], recorded[0][1])
    if mode not in ACTION_MODES:
        raise BundleError(f"action_mode {mode!r} from {origin} is not one of {ACTION_MODES}")
    return mode, origin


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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(directory: Path) -> dict:
    files = {}
    for p in sorted(directory.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            rel = p.relative_to(directory).as_posix()
            files[rel] = {"sha256": _sha256(p), "bytes": p.stat().st_size}
    manifest = {"format": BUNDLE_FORMAT, "version": BUNDLE_VERSION, "files": files}
    (directory / MANIFEST).write_text(json.dumps(manifest, indent=2))
    return manifest


def verify_manifest(directory: Path) -> None:
    manifest_path = directory / MANIFEST
    if not manifest_path.is_file():
        raise BundleError(f"{directory}: no {MANIFEST}; not an export bundle")
    manifest = json.loads(manifest_path.read_text())
    listed = manifest.get("files", {})
    on_disk = {str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file() and p.name != MANIFEST}
    for required in (BUNDLE_META, CONFIG, WEIGHTS):
        if required not in listed:
            raise BundleError(f"{manifest_path}: does not list {required} (incomplete manifest)")
    extra = sorted(on_disk - set(listed))
    if extra:
        raise BundleError(f"{directory}: files not in {MANIFEST} (added after export?): {extra[:5]}")
    for rel, entry in listed.items():
        p = directory / rel
        if not p.is_file():
            raise BundleError(f"{p}: listed in {MANIFEST} but missing")
        if "bytes" in entry and p.stat().st_size != int(entry["bytes"]):
            raise BundleError(f"{p}: size differs from {MANIFEST} (corrupted or edited)")
        if _sha256(p) != entry["sha256"]:
            raise BundleError(f"{p}: sha256 differs from {MANIFEST} (corrupted or edited)")


def _horizon(policy_cfg: dict) -> int | None:
    for key in ("chunk_size", "horizon", "action_horizon", "n_action_steps"):
        if isinstance(policy_cfg.get(key), int):
            return int(policy_cfg[key])
    return None


def _feature_shapes(policy_cfg: dict, which: str) -> dict[str, list[int]]:
    feats = policy_cfg.get(which) or {}
    return {k: list(v.get("shape", [])) for k, v in feats.items() if isinstance(v, dict)}


def _count_parameters(weights: Path) -> int:
    from safetensors import safe_open

    n = 0
    with safe_open(str(weights), framework="np") as f:
        for k in f.keys():
            n += int(np.prod(f.get_slice(k).get_shape()))
    return n


# Config fields that only matter when a policy is *built for training* (pretrained init from
# local directories): the bundle's weights already contain the result, and those directories do
# not exist on a robot, so the bundle's config.json drops them.
INIT_ONLY_FIELDS = ("pretrained_weights_path", "pretrained_vlm_path", "pretrained_groot_path")
# Fields naming a local tokenizer directory: copied into <bundle>/tokenizer/.
TOKENIZER_FIELDS = ("tokenizer_path", "tokenizer_name")
BUNDLED_TOKENIZER = "tokenizer"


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
    action_mode_source: str
    n_parameters: int
    files: dict = field(default_factory=dict)


def export_bundle(
    checkpoint: str | Path,
    out: str | Path,
    action_mode: str | None = None,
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
    train_cfg, train_cfg_path = find_train_config(src)
    mode, mode_source = resolve_action_mode(
        action_mode, policy_cfg, train_cfg, _dataset_roots(train_cfg)
    )

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    tmp.chmod(0o755)  # mkdtemp makes it private; a bundle is read by the serving user too
    try:
        shutil.copytree(src, tmp, dirs_exist_ok=True, symlinks=False)
        rewrites = make_self_contained(tmp)
        if train_cfg is not None and not (tmp / "train_config.json").exists():
            (tmp / "train_config.json").write_text(json.dumps(train_cfg, indent=2, default=str))
        (tmp / "normalization_stats.json").write_text(json.dumps(_processor_stats(tmp), indent=1))
        action_layout = layout.describe(mode)
        action_layout.update({"action_mode": mode, "action_mode_source": mode_source})
        (tmp / "action_layout.json").write_text(json.dumps(action_layout, indent=2))
        meta = {
            "format": BUNDLE_FORMAT,
            "version": BUNDLE_VERSION,
            "policy_type": policy_type,
            "horizon": _horizon(policy_cfg),
            "state_dim": layout.STATE_DIM,
            "action_dim": layout.ACTION_DIM,
            "image_keys": list(layout.IMAGE_KEYS),
            "input_features": _feature_shapes(policy_cfg, "input_features"),
            "output_features": _feature_shapes(policy_cfg, "output_features"),
            "action_mode": mode,
            "n_parameters": n_parameters,
            "source_checkpoint": str(src.resolve()),
            "train_config_file": str(train_cfg_path) if train_cfg_path else None,
            "bundled_tokenizer": (tmp / BUNDLED_TOKENIZER).is_dir(),
            "config_rewrites": rewrites,
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "dexroam_train_version": _package_version(),
        }
        (tmp / BUNDLE_META).write_text(json.dumps(meta, indent=2))
        (tmp / "README.md").write_text(model_card(meta, policy_cfg, train_cfg))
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
        mode_source,
        meta["n_parameters"],
        manifest["files"],
    )


def _package_version() -> str:
    from dexroam_train import __version__

    return __version__


def _check_bundle(directory: Path, device: str | None = None) -> None:
    """Load the bundle as a robot would and run one dummy observation through it."""
    bundle = load_bundle(directory, device=device, verify=True)
    result = bundle.infer(bundle.dummy_observation(), seed=0)
    actions = result["actions"]
    if actions.shape[-1] != layout.ACTION_DIM or not np.all(np.isfinite(actions)):
        raise BundleError(
            f"{directory}: check inference gave actions of shape {actions.shape} / non-finite"
        )


# ---------------------------------------------------------------------------- model card
_TRAIN_KEYS = (  # label, config path[, fallback path: train.lr/weight_decay null = the policy's preset]
    ("steps", ("train", "steps")),
    ("batch size", ("train", "batch_size")),
    ("learning rate", ("train", "lr"), ("policy", "optimizer_lr")),
    ("weight decay", ("train", "weight_decay"), ("policy", "optimizer_weight_decay")),
    ("warmup", ("train", "warmup_ratio")),
    ("seed", ("seed",)),
)


def _get(cfg: dict | None, path: tuple[str, ...]) -> Any:
    cur: Any = cfg
    for p in path:
        if not isinstance(cur, dict) or p not in cur:
            return None
        cur = cur[p]
    return cur


def _training_lines(train_cfg: dict | None) -> list[str]:
    """Model-card lines from a training config (dexroam Hydra config or LeRobot train_config)."""
    if not train_cfg:
        return ["No training config was saved with the checkpoint."]
    lines = []
    recipe = train_cfg.get("recipe")
    if isinstance(recipe, str):
        lines.append(f"- recipe: `{recipe}`")
    elif isinstance(recipe, dict):
        lines.append(f"- recipe: `{recipe.get('name')}`")
        for stage in ("stage1", "stage2"):
            if recipe.get(stage):
                lines.append(
                    f"  - {stage} mixture weights: `{json.dumps(recipe[stage], default=str)}`"
                )
    for label, *paths in _TRAIN_KEYS:
        value = next((v for v in (_get(train_cfg, p) for p in paths) if v is not None), None)
        if value is not None and not isinstance(value, (dict, list)):
            lines.append(f"- {label}: `{value}`")
    data = train_cfg.get("data") or train_cfg.get("dataset")
    if isinstance(data, dict):
        for source in layout.SOURCES:
            d = data.get(source)
            if isinstance(d, dict):
                roots = d.get("roots") or d.get("root") or d.get("repo_id")
                n = d.get("num_episodes")
                lines.append(
                    f"- {source} data: `{roots}` "
                    f"(training episodes: {n if n is not None else 'all'})"
                )
        if data.get("mixed_roots"):
            lines.append(f"- mixed human+robot data: `{data['mixed_roots']}`")
        if data.get("normalization"):
            lines.append(f"- normalization stats: `{data['normalization']}`")
        if "repo_id" in data or "root" in data:
            lines.append(f"- dataset: `{data.get('repo_id')}` at `{data.get('root')}`")
    if len(lines) == 0:
        lines.append("The saved training config has none of the usual fields.")
    lines.append("- full training config: `train_config.json`")
    return lines


_POLICY_KEYS = (
    "variant",
    "preset",
    "chunk_size",
    "n_action_steps",
    "num_inference_steps",
    "num_inference_timesteps",
    "per_source_stats",
    "embodiment_of_source",
    "dtype",
)


def _policy_settings(policy_cfg: dict) -> str:
    parts = [f"{k}=`{policy_cfg[k]}`" for k in _POLICY_KEYS if policy_cfg.get(k) is not None]
    norm = policy_cfg.get("normalization_mapping")
    if isinstance(norm, dict):
        parts.append("normalization " + ", ".join(f"{k.lower()}=`{v}`" for k, v in norm.items()))
    return "; ".join(parts) or "(see config.json)"


def model_card(meta: dict, policy_cfg: dict, train_cfg: dict | None) -> str:
    rows = []
    desc = layout.describe()
    for c in layout.ACTION_COMPONENTS:
        sem = c.semantics
        if c.kind == "pose9" and meta["action_mode"] == "absolute":
            sem = "absolute (action_mode=absolute)"
        rows.append(f"| {c.start}:{c.stop} | {c.name} | {c.kind} | {sem} | {c.units} |")
    state_rows = [
        f"| {c.start}:{c.stop} | {c.name} | {c.kind} | {c.units} |" for c in layout.STATE_COMPONENTS
    ]
    inputs = (
        "\n".join(f"- `{k}`: {v}" for k, v in meta["input_features"].items()) or "- (not recorded)"
    )
    n = meta["n_parameters"]
    return f"""# {meta["policy_type"]} deployment bundle

Exported by dexroam-train {meta["dexroam_train_version"]} on {meta["created_utc"]} from
`{meta["source_checkpoint"]}`.

- policy type: `{meta["policy_type"]}` (LeRobot PreTrainedPolicy: config.json, model.safetensors)
- policy settings: {_policy_settings(policy_cfg)}
- parameters: {n:,} ({n * 4 / 2**20:.1f} MiB in float32)
- action chunk horizon: {meta["horizon"]}
- state: {meta["state_dim"]}-D `{layout.STATE_KEY}`; action: {meta["action_dim"]}-D
- action mode: `{meta["action_mode"]}`
- normalization: inside `policy_preprocessor.json` / `policy_postprocessor.json` (+ their
  `.safetensors` state; readable copy in `normalization_stats.json`); outputs are unnormalized

## Inputs

{inputs}
- `task`: the language instruction (str)

## Training

{chr(10).join(_training_lines(train_cfg))}

## Action layout

rot6d: {desc["rot6d"]}. Relative poses: {desc["relative_pose"]}. Base: {desc["planar"]}.

| slice | component | kind | semantics | units |
|---|---|---|---|---|
{chr(10).join(rows)}

State:

| slice | component | kind | units |
|---|---|---|---|
{chr(10).join(state_rows)}

`dexroam_train.action_decoder.ActionDecoder` turns a chunk and the current state into absolute
commands: EE/torso targets T_(k+1) = T_k dT_k from the state's poses, hand targets clipped to the
XHand limits, head clipped to its limits, base displacements and the integrated base path.

## Load and serve

```python
from dexroam_train.export import load_bundle
policy = load_bundle("<this directory>", device="cuda")   # or "cpu"
out = policy.infer({{
    "observation.images.head_stereo_left": left_rgb_uint8,    # (H, W, 3)
    "observation.images.head_stereo_right": right_rgb_uint8,  # (H, W, 3)
    "observation.state": state_53,                            # (53,) float32
    "task": "pick up the cup",
}})
out["actions"]   # (H, 56) unnormalized
out["commands"]  # absolute targets (ActionDecoder.to_dict())
```

```bash
python -m dexroam_train.serve <this directory> --transport websocket --port 8000   # or zmq
```

Client: `dexroam_train.serve.PolicyClient(host, port, transport).infer(obs)`. See
docs/deployment.md. `manifest.json` lists the sha256 of every file (checked on load).
"""


# ============================================================================ load
class BundlePolicy:
    """A loaded bundle: `infer(observation) -> {"actions": (H, 56), "commands": {...}}`."""

    def __init__(
        self,
        directory: Path,
        policy: Any,
        preprocessor: Any,
        postprocessor: Any,
        meta: dict,
        device: str,
    ):
        self.directory = directory
        self.policy = policy
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.meta = meta
        self.device = device
        self.decoder = ActionDecoder(meta.get("action_mode", "relative"))
        self._warned_sizes: set[tuple[int, ...]] = set()
        self.action_layout = json.loads((directory / "action_layout.json").read_text())

    @property
    def metadata(self) -> dict:
        """What a server tells its clients on connect."""
        return {
            "policy_type": self.meta["policy_type"],
            "horizon": self.meta.get("horizon"),
            "state_dim": layout.STATE_DIM,
            "action_dim": layout.ACTION_DIM,
            "image_keys": list(layout.IMAGE_KEYS),
            "input_features": self.meta.get("input_features", {}),
            "action_mode": self.decoder.action_mode,
            "action_layout": self.action_layout,
            "n_parameters": self.meta.get("n_parameters"),
            "bundle_format": f"{BUNDLE_FORMAT}/{self.meta.get('version')}",
        }

    def reset(self) -> None:
        self.policy.reset()

    # -- inference
    def validate(self, observation: dict) -> None:
        if not isinstance(observation, dict):
            raise ValueError(f"observation must be a dict, got {type(observation).__name__}")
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
        task = observation.get("task")
        if not isinstance(task, str) or not task.strip():
            got = "missing" if task is None else f"{type(task).__name__} {task!r}"[:80]
            raise ValueError(f"observation['task'] must be the task instruction (a non-empty str), got {got}")
        for name in layout.POSE_COMPONENTS:  # rot6d = two rows of a rotation: unit, orthogonal
            sl = layout.state_slice(name)
            r = state[sl][3:9].astype(np.float64).reshape(2, 3)
            n0, n1, dot = np.linalg.norm(r[0]), np.linalg.norm(r[1]), float(r[0] @ r[1])
            if abs(n0 - 1) > ROT6D_TOLERANCE or abs(n1 - 1) > ROT6D_TOLERANCE or abs(dot) > ROT6D_TOLERANCE:
                raise ValueError(
                    f"observation[{layout.STATE_KEY!r}][{sl.start}:{sl.stop}] ({name}): the rot6d part "
                    f"[{sl.start + 3}:{sl.stop}] is not two orthonormal rotation rows (norms {n0:.3f}, "
                    f"{n1:.3f}, dot {dot:.3f})"
                )
        self._check_image_size(observation)

    def _check_image_size(self, observation: dict) -> None:
        """Other camera sizes are letterboxed by the policy, but they shift its inputs from what it
        was trained on: say so once per size."""
        for key in layout.IMAGE_KEYS:
            trained = (self.meta.get("input_features", {}).get(key) or [])[-2:]
            got = list(np.asarray(observation[key]).shape[:2])
            if len(trained) == 2 and got != list(trained) and tuple(got) not in self._warned_sizes:
                self._warned_sizes.add(tuple(got))
                logger.warning("%s is %dx%d, the policy was trained on %dx%d (letterboxed, but the "
                               "inputs differ from training)", key, got[1], got[0], trained[1], trained[0])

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
        batch["task"] = [observation["task"]]
        # A deployed policy drives the robot: its embodiment / normalization source is "robot".
        batch[layout.SOURCE_ID_KEY] = torch.tensor([layout.source_id("robot")], dtype=torch.long)
        return batch

    def predict_chunk(self, observation: dict, seed: int | None = None) -> np.ndarray:
        """(H, 56) float32 unnormalized actions."""
        import torch

        self.validate(observation)
        batch = self.to_batch(observation)
        with torch.inference_mode():
            batch = self.preprocessor(batch)
            if seed is not None:  # the flow-matching noise: same seed -> same chunk
                torch.manual_seed(seed)
            chunk = self.policy.predict_action_chunk(batch)
            chunk = self.postprocessor(chunk)
        chunk = chunk.detach().float().cpu().numpy()
        return chunk[0] if chunk.ndim == 3 else chunk

    def infer(self, observation: dict, seed: int | None = None) -> dict:
        actions = self.predict_chunk(observation, seed=seed)
        state = np.asarray(observation[layout.STATE_KEY], dtype=np.float64)
        commands = self.decoder.decode(actions, state).to_dict()
        return {"actions": actions.astype(np.float32), "commands": commands}

    def dummy_observation(self, height: int | None = None, width: int | None = None) -> dict:
        """A valid observation (grey images, a neutral state) for checks and warm-up."""
        from dexroam_train import geometry as geo

        shape = self.meta.get("input_features", {}).get(layout.IMAGE_KEYS[0]) or [3, 48, 64]
        h = height or int(shape[-2])
        w = width or int(shape[-1])
        state = np.zeros(layout.STATE_DIM, dtype=np.float32)
        for name in layout.POSE_COMPONENTS:
            state[layout.state_slice(name)] = geo.matrix_to_pose9(np.eye(4))
        obs = {k: np.full((h, w, 3), 127, dtype=np.uint8) for k in layout.IMAGE_KEYS}
        obs[layout.STATE_KEY] = state
        obs["task"] = "warm-up"
        return obs


def load_bundle(
    path: str | Path,
    device: str | None = None,
    verify: bool = True,
    compile_backend: str | None = None,
    dtype: str | None = None,
) -> BundlePolicy:
    """Load an export bundle (no Hydra, no training code).

    compile_backend: None runs eager; "inductor" torch.compiles the policy's repeated sampling
    step (CUDA graphs on a GPU: the per-op launch cost bounds batch-1 latency there); the first
    inference then pays the compile time, so warm up before serving.
    dtype: None keeps the trained dtypes; "bfloat16" casts the weights for GPU serving (pi0.5
    keeps its norms float32), "float32" for exact CPU inference."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig

    from dexroam_train.policies.common.processing import load_pre_post_processors
    from dexroam_train.policies.factory import get_policy_class, get_processor_factory

    directory = Path(path).expanduser().resolve()
    meta_path = directory / BUNDLE_META
    if not meta_path.is_file():
        raise BundleError(
            f"{directory}: no {BUNDLE_META}; not an export bundle (python -m dexroam_train.export)"
        )
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != BUNDLE_FORMAT or int(meta.get("version", 0)) > BUNDLE_VERSION:
        raise BundleError(
            f"{meta_path}: format {meta.get('format')}/{meta.get('version')} "
            "not readable by this version"
        )
    if verify:
        verify_manifest(directory)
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
        if dtype not in INFERENCE_DTYPES:
            raise BundleError(f"dtype {dtype!r}: expected one of {list(INFERENCE_DTYPES)}")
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
    return BundlePolicy(directory, policy, pre, post, meta, device)


# ============================================================================ CLI
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m dexroam_train.export",
        description="Training checkpoint -> deployment bundle.",
    )
    parser.add_argument(
        "checkpoint", help="pretrained_model/ dir, checkpoints/<step>/, or a run directory"
    )
    parser.add_argument("out", help="bundle directory to write (must not exist unless --overwrite)")
    parser.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        default=None,
        help="override the action mode (default: read from the dataset meta / configs)",
    )
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--no-check", action="store_true", help="skip the load-and-infer check")
    parser.add_argument(
        "--check-device", default=None, help="device of the check (default: cuda if available)"
    )
    args = parser.parse_args(argv)
    try:
        s = export_bundle(
            args.checkpoint,
            args.out,
            args.action_mode,
            args.overwrite,
            check=not args.no_check,
            check_device=args.check_device,
        )
    except BundleError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    total = sum(f["bytes"] for f in s.files.values())
    print(
        f"wrote bundle {s.bundle}: {s.policy_type}, horizon {s.horizon}, "
        f"{s.n_parameters:,} parameters, action_mode {s.action_mode} ({s.action_mode_source}), "
        f"{len(s.files)} files, {total / 2**20:.1f} MiB"
    )


if __name__ == "__main__":
    main()
