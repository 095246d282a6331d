"""The bundle's model card (README.md), filled from `templates/model_card.md`.

The wording lives in the template (package data); this module only computes the values.
"""

from __future__ import annotations

from importlib import resources
from string import Template

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace
from dexroam_train.deploy.training_record import (
    LEROBOT_TRAIN_CONFIG,
    TrainingRecord,
    no_record_lines,
)

TEMPLATE = "model_card.md"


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


def _action_rows(space: ActionSpace) -> str:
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


def model_card(meta: dict, policy_cfg: dict, training: TrainingRecord | None) -> str:
    """README.md of a bundle from its bundle.json fields, policy config and training config."""
    space = ActionSpace.parse(policy_cfg["action_mode"], where="config.json action_mode")
    desc = space.describe()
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
        "action_mode": space.mode,
        "inputs": inputs or "- (not recorded)",
        "training_lines": "\n".join(
            [*training.lines, f"- full training config: `{LEROBOT_TRAIN_CONFIG}`"]
            if training
            else no_record_lines()
        ),
        "rot6d": desc["rot6d"],
        "relative_pose": desc["relative_pose"],
        "planar": desc["planar"],
        "action_rows": _action_rows(space),
        "state_rows": _state_rows(),
    }
    return load_template().substitute(values)
