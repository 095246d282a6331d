"""Stock `lerobot-train` trains dexroam_groot (tiny) on CPU, run with the README's own command
line (parsed out of README.md's code block; only where the data and outputs are, how many steps
and the chunk are the test's), on a converted dataset with robot and human episodes (the
project's DexRoam HDF5 converter path), and its checkpoint loads back."""

from __future__ import annotations

from pathlib import Path

import torch

from dexroam_train.core import layout


def _with_values(args: list[str], values: dict[str, str]) -> list[str]:
    """`args` with the value of each `--key=` of `values` replaced; every key must be there."""
    out, seen = [], set()
    for arg in args:
        key = arg.split("=", 1)[0]
        if key in values:
            arg, _ = f"{key}={values[key]}", seen.add(key)
        out.append(arg)
    assert seen == set(values), f"README's lerobot-train command lacks {set(values) - seen}"
    return out


def test_the_readme_lerobot_train_command_trains_and_its_checkpoint_loads(
    tmp_path: Path, converted_dataset, lerobot_train_commands, run_lerobot_train_args
) -> None:
    (readme_command,) = lerobot_train_commands("README.md")
    assert readme_command[0] == "lerobot-train"
    root = converted_dataset(tmp_path / "ds", lengths=(12, 12), sources=("robot", "human"))
    out = tmp_path / "train"
    args = _with_values(
        readme_command[1:],
        {
            "--dataset.repo_id": converted_dataset.repo_id,
            "--dataset.root": str(root),
            "--output_dir": str(out),
            "--steps": "2",
            "--batch_size": "2",
        },
    )
    # a tiny run: a short chunk, no worker processes, the checkpoint at the last step
    size = ["--policy.chunk_size=8", "--policy.n_action_steps=8", "--num_workers=0"]
    proc = run_lerobot_train_args([*args, *size, "--save_freq=2", "--log_freq=1"], tmp_path)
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
    assert policy.config.preset == "tiny"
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
