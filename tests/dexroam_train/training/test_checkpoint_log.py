"""Saving a checkpoint logs the directory it ends up in, never the temporary `.tmp-*` one it is
written to first (huggingface_hub names that one when it saves the weights)."""

from __future__ import annotations

import logging
from pathlib import Path

import torch

from dexroam_train.training.checkpoints import save_checkpoint


def test_the_log_names_the_final_checkpoint_not_the_temporary_one(tmp_path: Path, caplog) -> None:
    from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
    from dexroam_train.policies.groot.modeling_groot import DexroamGrootPolicy

    torch.manual_seed(0)
    policy = DexroamGrootPolicy(DexroamGrootConfig(device="cpu"))
    caplog.set_level(logging.INFO)  # huggingface_hub's INFO line names the directory it wrote
    final = save_checkpoint(tmp_path / "run", 4, 10, policy, None, None, None, None, None)
    messages = [r.getMessage() for r in caplog.records]
    assert final.is_dir() and final.name == "000004"
    assert not any(".tmp-" in m for m in messages), messages
    assert f"checkpoint of step 4 saved to {final}" in messages
    assert not any(p.name.startswith(".tmp-") for p in final.parent.iterdir())
