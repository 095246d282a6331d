"""The bundle's model card (README.md), filled from `templates/model_card.md`.

The wording lives in the template (package data); this module only computes the values.
"""

from __future__ import annotations

import json
from importlib import resources
from string import Template
from typing import Any

from dexroam_train import layout
from dexroam_train.action_space import ActionSpace

TEMPLATE = "model_card.md"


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


def _action_rows(action_mode: str) -> str:
    space = ActionSpace.parse(action_mode, where="bundle.json action_mode")
    rows = []
    for c in layout.ACTION_COMPONENTS:
        sem = "relative" if space.is_relative(c.name) else "absolute"
        if sem != c.semantics:
            sem = f"{sem} (action_mode={space.mode})"
        rows.append(f"| {c.start}:{c.stop} | {c.name} | {c.kind} | {sem} | {c.units} |")
    return "\n".join(rows)


def _state_rows() -> str:
    return "\n".join(
        f"| {c.start}:{c.stop} | {c.name} | {c.kind} | {c.units} |" for c in layout.STATE_COMPONENTS
    )


def load_template() -> Template:
    text = resources.files("dexroam_train.deploy").joinpath("templates", TEMPLATE).read_text()
    return Template(text)


def model_card(meta: dict, policy_cfg: dict, train_cfg: dict | None) -> str:
    """README.md of a bundle from its bundle.json fields, policy config and training config."""
    desc = layout.describe(meta["action_mode"])
    n = int(meta["n_parameters"])
    inputs = "\n".join(f"- `{k}`: {v}" for k, v in meta["input_features"].items())
    values = {
        "policy_type": meta["policy_type"],
        "dexroam_train_version": meta["dexroam_train_version"],
        "created_utc": meta["created_utc"],
        "source_checkpoint": meta["source_checkpoint"],
        "policy_settings": _policy_settings(policy_cfg),
        "n_parameters": f"{n:,}",
        "size_mib": f"{n * 4 / 2**20:.1f}",
        "horizon": meta["horizon"],
        "state_dim": meta["state_dim"],
        "state_key": layout.STATE_KEY,
        "action_dim": meta["action_dim"],
        "action_mode": meta["action_mode"],
        "action_mode_source": meta.get("action_mode_source", "not recorded"),
        "inputs": inputs or "- (not recorded)",
        "training_lines": "\n".join(_training_lines(train_cfg)),
        "rot6d": desc["rot6d"],
        "relative_pose": desc["relative_pose"],
        "planar": desc["planar"],
        "action_rows": _action_rows(meta["action_mode"]),
        "state_rows": _state_rows(),
    }
    return load_template().substitute(values)
