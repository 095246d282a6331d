"""pi0.5-style processor (quantile norm, state tokens, prompt) and stock lerobot-train on CPU."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexroam_train.core import layout
from dexroam_train.policies.pi05.backbone import make_att_2d_masks
from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config
from dexroam_train.policies.pi05.processor_pi05 import (
    discretize_state,
    make_dexroam_pi05_pre_post_processors,
    make_prompt,
)

pytestmark = pytest.mark.usefixtures("single_thread")


def test_discretize_state_matches_openpi_digitize() -> None:
    x = torch.tensor([[-1.0, -0.999, 0.0, 0.5, 0.99999, 1.0, 3.0, -3.0]])
    edges = np.linspace(-1, 1, 256 + 1)[:-1]
    expected = np.digitize(x.numpy(), bins=edges) - 1  # openpi and LeRobot do not clip
    assert torch.equal(discretize_state(x), torch.as_tensor(expected))
    # above 1 stays in the last bin; below -1 is -1 (as openpi writes it into the prompt)
    assert discretize_state(x)[0].tolist() == [0, 0, 128, 192, 255, 255, 255, -1]


def test_prompt_format_and_quantile_normalized_state_tokens(
    tiny_pi05_config, policy_stats, raw_batch
) -> None:
    assert make_prompt(" open_the\ndrawer ", torch.tensor([0, 17, 255])) == (
        "Task: open the drawer, State: 0 17 255;\nAction: "
    )
    cfg = tiny_pi05_config()
    st = policy_stats()
    pre, post = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=st)
    raw = raw_batch(horizon=cfg.chunk_size)
    q01 = torch.as_tensor(st[layout.STATE_KEY]["q01"])
    q99 = torch.as_tensor(st[layout.STATE_KEY]["q99"])
    raw[layout.STATE_KEY][0] = q01  # normalizes to -1 -> bin 0
    raw[layout.STATE_KEY][1] = q99  # normalizes to +1 -> bin 255
    out = pre(raw)
    tok = pre.steps[3].tokenizer  # after the rename, batch and normalizer steps
    ids, mask = out["observation.language.tokens"], out["observation.language.attention_mask"]
    assert ids.shape == (2, cfg.tokenizer_max_length) and mask.dtype == torch.bool
    assert ids[0, 0] == tok.bos_token_id  # BOS first, as openpi's tokenizer
    text0 = tok.decode(ids[0][mask[0]][1:])
    assert text0 == f"Task: {raw['task'][0]}, State: {' '.join(['0'] * 53)};\nAction: "
    text1 = tok.decode(ids[1][mask[1]][1:])
    assert text1.endswith(f"State: {' '.join(['255'] * 53)};\nAction: ")
    # quantile normalization of the action target, and unnormalized outputs
    a_q01 = torch.as_tensor(st[layout.ACTION_KEY]["q01"])
    a_q99 = torch.as_tensor(st[layout.ACTION_KEY]["q99"])
    expected = 2 * (raw[layout.ACTION_KEY] - a_q01) / (a_q99 - a_q01) - 1
    torch.testing.assert_close(out[layout.ACTION_KEY], expected, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(
        post(out[layout.ACTION_KEY]), raw[layout.ACTION_KEY], atol=1e-4, rtol=1e-4
    )


def test_missing_task_or_state_is_a_clear_error(tiny_pi05_config, raw_batch, policy_stats) -> None:
    cfg = tiny_pi05_config()
    pre, _ = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=policy_stats())
    raw = raw_batch(horizon=cfg.chunk_size)
    del raw["task"]
    with pytest.raises(KeyError, match="task"):
        pre(raw)
    with pytest.raises(ValueError, match="tokenizer_path"):
        make_dexroam_pi05_pre_post_processors(DexroamPi05Config.real(device="cpu"), policy_stats())


def test_stock_lerobot_train_two_steps_on_a_converted_dataset(
    tmp_path, converted_dataset, run_lerobot_train
) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from dexroam_train.policies.common.processing import load_pre_post_processors
    from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

    root = converted_dataset(tmp_path / "ds")
    out = tmp_path / "run"
    proc = run_lerobot_train(
        root,
        out,
        [
            "--policy.type=dexroam_pi05",
            "--policy.variant=tiny",
            "--policy.chunk_size=8",
            "--policy.n_action_steps=8",
        ],
    )
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-4000:])
    log = proc.stdout + proc.stderr
    assert "step:2" in log and "loss:" in log
    ckpt = out / "checkpoints" / "000002" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert (
        config["type"] == "dexroam_pi05"
        and config["chunk_size"] == 8
        and config["variant"] == "tiny"
    )
    # the checkpoint loads back and predicts unnormalized 56-D chunks for a dataset frame
    policy = DexroamPi05Policy.from_pretrained(ckpt)
    pre, post = load_pre_post_processors(ckpt)
    ds = LeRobotDataset(converted_dataset.repo_id, root=root, video_backend="pyav")
    frame = ds[3]
    batch = {k: v for k, v in frame.items() if k.startswith("observation.")}
    batch["task"] = frame["task"]
    chunk = post(policy.predict_action_chunk(pre(batch)))
    assert chunk.shape == (1, 8, layout.ACTION_DIM) and torch.isfinite(chunk).all()


@pytest.mark.parametrize(
    ("name", "variant", "width"), [("pi05", "real", 2048), ("pi05_tiny", "tiny", 64)]
)
def test_hydra_policy_configs_build_the_config(name: str, variant: str, width: int) -> None:
    from importlib.resources import files

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    node = OmegaConf.load(str(files("dexroam_train.conf") / "policy" / f"{name}.yaml"))
    config = instantiate(node, _convert_="all")
    assert isinstance(config, DexroamPi05Config)
    assert (config.variant, config.vlm_width, config.chunk_size, config.num_inference_steps) == (
        variant,
        width,
        32,
        10,
    )
    assert config.type == "dexroam_pi05"


def test_per_source_stats_select_the_state_tokens_by_source_id(
    tiny_pi05_config, raw_batch, policy_stats
) -> None:
    cfg = tiny_pi05_config(per_source_stats=True)
    per_source = {"robot": policy_stats(0), "human": policy_stats(1)}
    per_source["human"][layout.STATE_KEY]["q01"] = (
        per_source["human"][layout.STATE_KEY]["q01"] + 0.5
    )
    per_source["human"][layout.STATE_KEY]["q99"] = (
        per_source["human"][layout.STATE_KEY]["q99"] + 0.5
    )
    pre, _ = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=per_source)
    raw = raw_batch(horizon=cfg.chunk_size)
    raw[layout.STATE_KEY][1] = raw[layout.STATE_KEY][0]  # same state, different sources
    raw["task"] = [raw["task"][0]] * 2
    raw[layout.SOURCE_ID_KEY] = torch.tensor([layout.source_id("robot"), layout.source_id("human")])
    out = pre(raw)
    ids, mask = out["observation.language.tokens"], out["observation.language.attention_mask"]
    assert not torch.equal(ids[0][mask[0]], ids[1][mask[1]])
    raw[layout.SOURCE_ID_KEY] = torch.tensor([layout.source_id("robot")] * 2)
    out = pre(raw)
    assert torch.equal(out["observation.language.tokens"][0], out["observation.language.tokens"][1])


def test_paper_config_fills_pi05s_three_image_slots_with_a_masked_third(
    compose_train, raw_batch, tiny_pi05_config
) -> None:
    from hydra.utils import instantiate

    from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

    cfg = compose_train(["+experiment=paper_pi05", "data.robot.roots=[/d/robot]"])
    assert instantiate(cfg.policy, _convert_="all", device="cpu").empty_cameras == 1
    torch.manual_seed(0)
    policy = DexroamPi05Policy(tiny_pi05_config(empty_cameras=1)).eval()
    raw = raw_batch(horizon=8)
    images, masks, tokens, token_masks = policy._inputs({**raw, **_tokens(policy)})
    # left view -> base_0_rgb, right view -> left_wrist_0_rgb, black right_wrist_0_rgb masked off
    assert images.shape[1] == 3 and masks.tolist() == [[True, True, False]] * 2
    assert torch.equal(images[:, 2], torch.full_like(images[:, 2], -1.0))
    left = policy._inputs(
        {**raw, **_tokens(policy), layout.IMAGE_KEYS[1]: raw[layout.IMAGE_KEYS[0]]}
    )[0]
    assert torch.equal(images[:, 0], left[:, 1])  # slot 0 is the left view, slot 1 the right
    # the masked slot is invisible: other pixels there change no valid prefix feature
    pwe = policy.model.paligemma_with_expert
    outs = []
    for third in (images[:, 2], torch.rand_like(images[:, 2]) * 2 - 1):
        embs, pad, ar = policy.model.embed_prefix(
            torch.stack([images[:, 0], images[:, 1], third], 1), masks, tokens, token_masks
        )
        with torch.no_grad():
            out, _, _ = pwe(embs, None, make_att_2d_masks(pad, ar), torch.cumsum(pad.long(), 1) - 1)
        outs.append(out[pad])
    patches = (policy.config.image_size // policy.config.vision_patch_size) ** 2
    assert int((~pad[0]).sum()) >= patches  # the third slot's tokens are padding
    torch.testing.assert_close(outs[0], outs[1], atol=1e-6, rtol=0)


def _tokens(policy) -> dict:
    ids = torch.randint(
        0, policy.config.vocab_size, (2, 12), generator=torch.Generator().manual_seed(0)
    )
    return {
        "observation.language.tokens": ids,
        "observation.language.attention_mask": torch.ones(2, 12, dtype=torch.bool),
    }
