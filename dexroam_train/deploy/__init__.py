"""Deployment: bundles and the policy servers.

- `export`: checkpoint -> bundle (atomic, manifest, recorded action mode, model card from
  `templates/model_card.md`). The bundle's file names and integrity checks
  (`dexroam_train.policies.bundle`) and the runtime that loads it
  (`dexroam_train.policies.runtime.load_policy`) live with the policies, below evaluation.
- `inputs`: client observations (openpi keys, Isaac-GR00T modalities) -> the runtime's.
- `websocket_server` (openpi's protocol), `zmq_server` (Isaac-GR00T's protocol), `serve` (CLI).

Attributes load lazily, so `import dexroam_train.deploy` stays cheap (no torch, no servers).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "export_bundle": "export",
    "ExportSummary": "export",
    "find_pretrained_dir": "export",
    "recorded_action_mode": "export",
    "InputMapping": "inputs",
    "WebsocketPolicyServer": "websocket_server",
    "ZmqPolicyServer": "zmq_server",
    "make_server": "serve",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
