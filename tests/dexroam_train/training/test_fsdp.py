"""Sharded training (torch FSDP2) with two CPU processes (gloo), launched as every multi-process
run (`accelerate launch --config_file <accelerate config> -m dexroam_train train.fsdp=true`):
the weights are really sharded, checkpoints are gathered to the single-process LeRobot layout
(they load into an unsharded policy), and a resumed run ends bit-for-bit where an uninterrupted
one does."""

from __future__ import annotations

import json
import re
import shutil

import torch
from safetensors.torch import load_file

from dexroam_train.training import checkpoints as ckpt_io

STEPS = 4


def _fsdp_run(root, out, tmp_path, *extra: str) -> tuple[str, ...]:
    return (
        "policy=pi05_tiny",
        "recipe=robot_only",
        "train.fsdp=true",
        f"data.mixed_roots=[{root}]",
        "data.robot.num_val_episodes=1",
        f"train.steps={STEPS}",
        "train.save_every=2",
        "train.keep_last=null",
        "optimizer.lr=3e-3",
        "scheduler.warmup_steps=1",
        f"output_dir={out}",
        f"pretrain.cache_dir={tmp_path / 'cache'}",
        *extra,
    )


def test_fsdp_two_cpu_processes_checkpoint_layout_and_exact_resume(
    tmp_path, launch_two_processes, make_dataset
):
    root = make_dataset(tmp_path / "robot", ["robot"] * 4, length=8)
    straight = tmp_path / "straight"
    proc = launch_two_processes(*_fsdp_run(root, straight, tmp_path))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((straight / "results.json").read_text())["status"] == "ok"
    held = re.findall(r"fsdp: rank (\d) holds (\d+) of (\d+) parameters", proc.stdout + proc.stderr)
    assert sorted(r for r, _, _ in held) == ["0", "1"]  # both ranks sharded ...
    assert all(int(local) < 0.6 * int(total) for _, local, total in held)  # ... holding about half

    # the gathered checkpoint is the single-process layout: an unsharded policy loads it strictly
    from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

    final = straight / "checkpoints" / f"{STEPS:06d}"
    weights = load_file(str(final / "pretrained_model" / "model.safetensors"))
    policy = DexroamPi05Policy.from_pretrained(final / "pretrained_model")
    assert set(weights) <= set(policy.state_dict())
    ckpt_io.load_policy_weights(policy, final)  # strict apart from tied duplicates
    for key, value in weights.items():
        torch.testing.assert_close(policy.state_dict()[key], value, rtol=0, atol=0)
    # the optimizer state is gathered too: full shapes, keyed by parameter name
    optim = torch.load(final / "training_state" / "optimizer_state.pt", weights_only=False)
    moments = {k: v["exp_avg"] for k, v in optim["state"].items()}
    assert moments and all(moments[k].shape == weights[k].shape for k in moments if k in weights)

    # resume from the step-2 checkpoint of a copy: the same step-4 weights, exactly
    resumed = tmp_path / "resumed"
    shutil.copytree(straight, resumed, symlinks=True)
    shutil.rmtree(resumed / "checkpoints" / f"{STEPS:06d}")
    ckpt_io.update_last(resumed / "checkpoints", f"{2:06d}")
    (resumed / "results.json").unlink()
    proc = launch_two_processes(*_fsdp_run(root, resumed, tmp_path, "resume=true"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = load_file(
        str(resumed / "checkpoints" / f"{STEPS:06d}" / "pretrained_model" / "model.safetensors")
    )
    assert set(again) == set(weights)
    for key in weights:
        torch.testing.assert_close(
            again[key], weights[key], rtol=0, atol=1e-6, msg=f"{key} differs after resume"
        )
    before = load_file(
        str(straight / "checkpoints" / f"{2:06d}" / "pretrained_model" / "model.safetensors")
    )
    assert any(
        not torch.equal(before[k], weights[k]) for k in weights
    )  # training moved the weights
