"""Stock `lerobot-train` trains dexroam_groot (tiny) for 2 steps on CPU on a converted dataset with
robot and human episodes (the project's DexRoam HDF5 converter path), and its checkpoint loads back."""

from __future__ import annotations

from pathlib import Path

import torch

from dexroam_train.core import layout


def test_lerobot_train_two_steps_cpu(tmp_path: Path, converted_dataset, run_lerobot_train) -> None:
    root = converted_dataset(tmp_path / "ds", lengths=(12, 12), sources=("robot", "human"))
    out = tmp_path / "train"
    proc = run_lerobot_train(
        root,
        out,
        ["--policy.type=dexroam_groot", "--policy.chunk_size=8", "--policy.n_action_steps=8"],
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    assert "step:2" in proc.stdout + proc.stderr
    ckpt = out / "checkpoints" / "000002" / "pretrained_model"
    assert (ckpt / "model.safetensors").exists() and (ckpt / "config.json").exists()
    assert (ckpt / "policy_preprocessor.json").exists() and (
        ckpt / "policy_postprocessor.json"
    ).exists()

    # the checkpoint loads with our classes and predicts a 56-D chunk
    from dexroam_train.policies.common.processing import load_pre_post_processors
    from dexroam_train.policies.groot.modeling_groot import DexroamGrootPolicy

    policy = DexroamGrootPolicy.from_pretrained(ckpt)
    pre, post = load_pre_post_processors(ckpt)
    batch = {k: torch.rand(1, 3, 48, 64) for k in layout.IMAGE_KEYS}
    batch[layout.STATE_KEY] = torch.zeros(1, layout.STATE_DIM)
    batch["task"] = ["pick up the cup"]
    noise = torch.randn(1, 8, layout.ACTION_DIM)
    action = post(policy.predict_action_chunk(pre(batch), noise=noise))
    assert action.shape == (1, 8, layout.ACTION_DIM) and torch.isfinite(action).all()
    # LeRobot's own loader (what lerobot-eval / resume use) restores the same pipelines
    from lerobot.policies.factory import make_pre_post_processors

    pre2, post2 = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    torch.testing.assert_close(post2(policy.predict_action_chunk(pre2(batch), noise=noise)), action)
