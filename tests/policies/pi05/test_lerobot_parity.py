"""The project's pi0.5 is numerically LeRobot 0.7's own `pi05`.

LeRobot's PI05Policy is built at a tiny size with seeded random weights (tests/policies/pi05/conftest.py),
saved with its own `save_pretrained`, and the project's policy is initialized from that
checkpoint through its public pretrained-init path (`pretrained_weights_path`). For the same
inputs both give the same image tensors, prefix embeddings and prefix features (VLM output and
per-layer keys/values), the same velocity for the same (x_t, t), the same training loss for the
same noise and time, and the same sampled chunk for the same noise, to 1e-5 in float32 on CPU,
at LeRobot's padded action size (32). At 56-D only the re-initialized action projections differ.
Preprocessing: the same token ids for the same task and state (LeRobot's own pi05 processor
pipeline vs the project's, through one locally saved tokenizer that adds BOS as PaliGemma's does).
"""

from __future__ import annotations

import pytest
import torch
from lerobot.policies.common.vla_utils import (
    make_att_2d_masks as lerobot_att_2d_masks,
)
from lerobot.policies.common.vla_utils import (
    prepare_attention_masks_4d,
    resize_with_pad_torch,
)

from dexroam_train.core import layout
from dexroam_train.policies.pi05.backbone import make_att_2d_masks
from dexroam_train.policies.pi05.images import prepare_images
from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

pytestmark = pytest.mark.usefixtures("single_thread")

TOL = 1e-5
B = 2
PROJECTIONS = {
    "model.action_in_proj.weight",
    "model.action_in_proj.bias",
    "model.action_out_proj.weight",
    "model.action_out_proj.bias",
}


@pytest.fixture(scope="module")
def lerobot_checkpoint(tmp_path_factory, tiny_lerobot_pi05):
    """LeRobot's tiny pi05 and the directory its own save_pretrained wrote."""
    torch.manual_seed(0)
    policy = tiny_lerobot_pi05(seed=0)
    path = tmp_path_factory.mktemp("lerobot_pi05")
    policy.save_pretrained(path)
    return policy, path


@pytest.fixture(scope="module")
def model_batch(raw_batch, tiny_sizes):
    """Factory `model_batch(seed=1) -> dict`: both camera views (48x64 frames, resized by the
    policies) and ragged prompt tokens."""

    def model_batch(seed: int = 1) -> dict:
        raw = raw_batch(batch_size=B, horizon=tiny_sizes.chunk, seed=seed)
        batch = {k: raw[k] for k in layout.IMAGE_KEYS}
        g = torch.Generator().manual_seed(seed)
        tokens = torch.randint(0, tiny_sizes.vocab, (B, 24), generator=g)
        mask = torch.ones(B, 24, dtype=torch.bool)
        mask[1, 15:] = False
        batch["observation.language.tokens"] = tokens
        batch["observation.language.attention_mask"] = mask
        return batch

    return model_batch


def _max_diff(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.float() - b.float()).abs().max())


def test_lerobot_checkpoint_loads_through_the_pretrained_path(
    lerobot_checkpoint, matching_config
) -> None:
    lerobot_policy, path = lerobot_checkpoint
    ours = DexroamPi05Policy(matching_config(pretrained_weights_path=str(path)))
    report = ours.load_report
    assert report is not None and report.missing == [] and report.reinitialized == []
    assert set(report.loaded) == set(ours.state_dict())
    # only the two text heads are left out (pi0.5 trains no text loss)
    assert sorted(report.unused) == [
        "model.paligemma_with_expert.gemma_expert.lm_head.weight",
        "model.paligemma_with_expert.paligemma.lm_head.weight",
    ]
    theirs = lerobot_policy.state_dict()
    for src, dst in report.renamed.items():
        assert torch.equal(ours.state_dict()[dst], theirs[src]), dst


@pytest.mark.parametrize("attention", ["eager", "sdpa"])
def test_same_images_prefix_velocity_loss_and_chunk_at_32d(
    lerobot_checkpoint, attention: str, matching_config, model_batch, tiny_sizes
) -> None:
    lerobot_policy, path = lerobot_checkpoint
    cfg = matching_config(pretrained_weights_path=str(path), attention_implementation=attention)
    ours = DexroamPi05Policy(cfg).eval()
    batch = model_batch()
    tokens = batch["observation.language.tokens"]
    token_mask = batch["observation.language.attention_mask"]
    diffs: dict[str, float] = {}
    with torch.no_grad():
        # images: two views + LeRobot's empty camera (black, masked) = pi0.5's three slots
        lr_images, lr_masks = lerobot_policy._preprocess_images(batch)
        images, image_masks, _, _ = ours._inputs(batch)
        assert images.shape == (B, 3, 3, tiny_sizes.image_size, tiny_sizes.image_size)
        assert torch.equal(torch.stack(lr_masks, 1), image_masks)
        assert image_masks[:, :2].all() and not image_masks[:, 2].any()
        diffs["images"] = _max_diff(torch.stack(lr_images, 1), images)

        # prefix embeddings and masks
        lr_embs, lr_pad, lr_ar = lerobot_policy.model.embed_prefix(
            lr_images, lr_masks, tokens, token_mask
        )
        prefix = ours.model.embed_prefix(images, image_masks, tokens, token_mask)
        assert torch.equal(lr_pad, prefix[1]) and torch.equal(lr_ar.bool(), prefix[2])
        diffs["prefix embeddings"] = _max_diff(lr_embs, prefix[0])

        # prefix features: the VLM output and every layer's keys/values, at valid positions
        lr_pwe = lerobot_policy.model.paligemma_with_expert
        lr_pwe.paligemma.model.language_model.config._attn_implementation = (
            "eager"  # as sample_actions
        )
        positions = torch.cumsum(lr_pad, dim=1) - 1
        (lr_prefix_out, _), lr_kv = lr_pwe.forward(
            attention_mask=prepare_attention_masks_4d(lerobot_att_2d_masks(lr_pad, lr_ar)),
            position_ids=positions,
            past_key_values=None,
            inputs_embeds=[lr_embs, None],
            use_cache=True,
        )
        prefix_out, _, kv = ours.model.paligemma_with_expert(
            prefix[0], None, make_att_2d_masks(prefix[1], prefix[2]), positions, return_kv=True
        )
        valid = prefix[1]
        diffs["prefix output"] = _max_diff(lr_prefix_out[valid], prefix_out[valid])
        lr_layers = [(layer[0], layer[1]) for layer in lr_kv]
        assert len(lr_layers) == len(kv) == tiny_sizes.depth
        # (padded tokens never reach a valid one; their own rows differ, LeRobot's attend nowhere)
        keys = [
            (lk.transpose(1, 2)[valid], k.transpose(1, 2)[valid])
            for (lk, _), (k, _) in zip(lr_layers, kv)
        ]
        values = [
            (lv.transpose(1, 2)[valid], v.transpose(1, 2)[valid])
            for (_, lv), (_, v) in zip(lr_layers, kv)
        ]
        diffs["prefix keys"] = max(_max_diff(a, b) for a, b in keys)
        diffs["prefix values"] = max(_max_diff(a, b) for a, b in values)

        # velocity for the same (x_t, t): LeRobot's cached denoise step vs ours, cached and joint
        g = torch.Generator().manual_seed(2)
        x_t = torch.randn(B, tiny_sizes.chunk, 32, generator=g)
        t = torch.tensor([0.3, 0.85])
        lr_v = lerobot_policy.model.denoise_step(lr_pad, lr_kv, x_t, t)
        mask, suffix_positions = ours.model.suffix_mask_and_positions(prefix[1], tiny_sizes.chunk)
        v_cached = ours.model.velocity_cached(
            ours.model.prefix_kv_cache(prefix), mask, suffix_positions, x_t, t
        )
        v_joint = ours.model.velocity_joint(prefix, x_t, t)
        diffs["velocity (cached)"] = _max_diff(lr_v, v_cached)
        diffs["velocity (joint)"] = _max_diff(lr_v, v_joint)
        assert float(lr_v.abs().max()) > 0.1  # not a trivially zero field

        # training loss for the same noise and time: per element, then each policy's reduction
        actions = torch.randn(B, tiny_sizes.chunk, 32, generator=g)
        noise = torch.randn(B, tiny_sizes.chunk, 32, generator=g)
        lr_loss_elems = lerobot_policy.model.forward(
            lr_images, lr_masks, tokens, token_mask, actions, noise, t
        )
        v, u = ours.model(images, image_masks, tokens, token_mask, actions, noise, t)
        diffs["loss per element"] = _max_diff(lr_loss_elems, (v - u) ** 2)
        train_batch = {
            **batch,
            layout.ACTION_KEY: actions,
            "action_is_pad": torch.zeros(B, tiny_sizes.chunk, dtype=torch.bool),
        }
        train_batch["action_is_pad"][1, 5:] = True
        lerobot_policy.model.sample_noise = lambda shape, device: noise  # the same draws for both
        lerobot_policy.model.sample_time = lambda bsize, device: t
        try:
            lr_loss, _ = lerobot_policy.forward(train_batch)
            lr_per_sample, _ = lerobot_policy.forward(train_batch, reduction="none")
        finally:
            del lerobot_policy.model.sample_noise, lerobot_policy.model.sample_time
        loss, _ = ours.forward(train_batch, noise=noise, time=t)
        per_sample, _ = ours.forward(train_batch, reduction="none", noise=noise, time=t)
        diffs["loss"] = _max_diff(lr_loss, loss)
        diffs["loss per sample"] = _max_diff(lr_per_sample, per_sample)

        # sampled chunk for the same noise (10 Euler steps against the prefix cache)
        lr_chunk = lerobot_policy.predict_action_chunk(batch, noise=noise)
        chunk = ours.predict_action_chunk(batch, noise=noise)
        diffs["sampled chunk"] = _max_diff(lr_chunk, chunk)
        assert chunk.shape == (B, tiny_sizes.chunk, 32)
    print(
        f"max |LeRobot pi05 - ours| (float32, CPU, {attention}):",
        {k: f"{d:.2e}" for k, d in diffs.items()},
    )
    assert all(d <= TOL for d in diffs.values()), diffs


def test_at_56d_only_the_reinitialized_projections_differ(
    lerobot_checkpoint, model_batch, tiny_sizes, matching_config
) -> None:
    lerobot_policy, path = lerobot_checkpoint
    ours = DexroamPi05Policy(
        matching_config(action_dim=layout.ACTION_DIM, pretrained_weights_path=str(path))
    ).eval()
    report = ours.load_report
    assert {k for k, _, _ in report.reinitialized} == PROJECTIONS
    assert report.missing == [] and set(report.loaded) == set(ours.state_dict()) - PROJECTIONS
    # the fresh 56-D projections are the only difference: with LeRobot's 32-D weights in their
    # first 32 rows/columns (the rest zero) the first 32 velocity dims are LeRobot's
    with torch.no_grad():
        lr_model = lerobot_policy.model
        for name in ("action_in_proj", "action_out_proj"):
            getattr(ours.model, name).weight.zero_()
            getattr(ours.model, name).bias.zero_()
        ours.model.action_in_proj.weight[:, :32] = lr_model.action_in_proj.weight
        ours.model.action_in_proj.bias.copy_(lr_model.action_in_proj.bias)
        ours.model.action_out_proj.weight[:32] = lr_model.action_out_proj.weight
        ours.model.action_out_proj.bias[:32] = lr_model.action_out_proj.bias
        batch = model_batch(seed=3)
        noise = torch.randn(B, tiny_sizes.chunk, 32, generator=torch.Generator().manual_seed(4))
        noise56 = torch.cat(
            [noise, torch.randn(B, tiny_sizes.chunk, layout.ACTION_DIM - 32)], dim=2
        )
        chunk56 = ours.predict_action_chunk(batch, noise=noise56)
        lr_chunk = lerobot_policy.predict_action_chunk(batch, noise=noise)
    assert chunk56.shape == (B, tiny_sizes.chunk, layout.ACTION_DIM)
    assert _max_diff(chunk56[..., :32], lr_chunk) <= TOL


# ---- preprocessing ----


@pytest.fixture(scope="module")
def gemma_like_tokenizer_dir(tmp_path_factory):
    """The offline tiny BPE, saved locally, adding BOS itself as PaliGemma's tokenizer does."""
    from tokenizers.processors import TemplateProcessing

    from dexroam_train.policies.common.tokenizer import build_tiny_tokenizer

    tok = build_tiny_tokenizer()
    tok._tokenizer.post_processor = TemplateProcessing(
        single="<bos> $A", special_tokens=[("<bos>", tok.bos_token_id)]
    )
    path = tmp_path_factory.mktemp("tokenizer")
    tok.save_pretrained(path)
    return path


def test_same_token_ids_for_the_same_task_and_state(
    gemma_like_tokenizer_dir, lerobot_features, policy_stats, matching_config, raw_batch
) -> None:
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors

    from dexroam_train.policies.pi05.processor_pi05 import make_dexroam_pi05_pre_post_processors

    max_len = 200
    inputs, outputs = lerobot_features(layout.ACTION_DIM)
    lr_cfg = PI05Config(
        device="cpu",
        input_features=inputs,
        output_features=outputs,
        text_tokenizer_name=str(gemma_like_tokenizer_dir),
        tokenizer_max_length=max_len,
    )
    st = policy_stats(seed=5)
    lr_pre, _ = make_pi05_pre_post_processors(lr_cfg, dataset_stats=st)
    cfg = matching_config(
        action_dim=layout.ACTION_DIM,
        tokenizer_path=str(gemma_like_tokenizer_dir),
        tokenizer_max_length=max_len,
    )
    pre, _ = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=st)

    raw = raw_batch(batch_size=3, horizon=4, seed=6)
    raw["task"] = ["pick_up the cup\n", " open the drawer", "wipe the table"]
    q01 = torch.as_tensor(st[layout.STATE_KEY]["q01"])
    q99 = torch.as_tensor(st[layout.STATE_KEY]["q99"])
    raw[layout.STATE_KEY][2] = q01 - 0.3 * (q99 - q01)  # below -1 after normalization: bin -1
    raw[layout.STATE_KEY][1, :10] = q99[:10] + 1.0  # above 1: the last bin
    lr_out = lr_pre(
        {k: (v.clone() if isinstance(v, torch.Tensor) else list(v)) for k, v in raw.items()}
    )
    out = pre({k: (v.clone() if isinstance(v, torch.Tensor) else list(v)) for k, v in raw.items()})
    ids, mask = out["observation.language.tokens"], out["observation.language.attention_mask"]
    assert torch.equal(ids, lr_out["observation.language.tokens"])
    assert torch.equal(mask, lr_out["observation.language.attention_mask"])
    torch.testing.assert_close(
        out[layout.STATE_KEY], lr_out[layout.STATE_KEY], atol=1e-5, rtol=1e-5
    )
    # the prompt is pi0.5's, BOS first, with the out-of-range bins as LeRobot writes them
    tok = pre.steps[3].tokenizer  # after the rename, batch and normalizer steps
    text2 = tok.decode(ids[2][mask[2]][1:])
    assert ids[0, 0] == tok.bos_token_id
    assert text2 == f"Task: wipe the table, State: {' '.join(['-1'] * layout.STATE_DIM)};\nAction: "
    assert tok.decode(ids[0][mask[0]][1:]).startswith("Task: pick up the cup, State: ")
    assert " 255 255 255 255 255 255 255 255 255 255 " in tok.decode(ids[1][mask[1]])


@pytest.mark.parametrize("hw", [(480, 640), (48, 64), (224, 224), (300, 200)])
def test_same_image_tensors_as_lerobot_resize_with_pad(hw: tuple[int, int]) -> None:
    frames = torch.rand(2, 3, *hw, generator=torch.Generator().manual_seed(7))
    batch = {layout.IMAGE_KEYS[0]: frames, layout.IMAGE_KEYS[1]: frames.flip(-1)}
    images, masks = prepare_images(batch, layout.IMAGE_KEYS, 224, 1, torch.device("cpu"))
    for view, key in enumerate(layout.IMAGE_KEYS):
        src = batch[key]
        # LeRobot's pi05 `_preprocess_images`: channels-last resize_with_pad only when the size
        # differs, then [0, 1] -> [-1, 1]
        expected = src.permute(0, 2, 3, 1)
        if tuple(expected.shape[1:3]) != (224, 224):
            expected = resize_with_pad_torch(expected, 224, 224)
        expected = (expected * 2.0 - 1.0).permute(0, 3, 1, 2)
        assert torch.equal(images[:, view], expected)
    assert torch.equal(images[:, 2], torch.full_like(images[:, 2], -1.0)) and not masks[:, 2].any()
    # channels-last frames give the same tensors (LeRobot accepts both layouts)
    last = {k: v.permute(0, 2, 3, 1) for k, v in batch.items()}
    assert torch.equal(
        prepare_images(last, layout.IMAGE_KEYS, 224, 1, torch.device("cpu"))[0], images
    )


def test_bfloat16_keeps_lerobots_float32_parts_and_samples_alike(
    tmp_path, tiny_lerobot_pi05, model_batch, tiny_sizes, matching_config
) -> None:
    """Under bfloat16 the same tensors are float32 as in LeRobot's pi05 (SigLIP, projector,
    norms, adaRMS, flow heads), and the sampled chunks agree to bf16 precision."""
    torch.manual_seed(0)
    lerobot_policy = tiny_lerobot_pi05(seed=1, dtype=torch.bfloat16)
    lerobot_policy.save_pretrained(tmp_path)
    ours = DexroamPi05Policy(
        matching_config(dtype="bfloat16", pretrained_weights_path=str(tmp_path))
    ).eval()
    theirs = {k: v.dtype for k, v in lerobot_policy.state_dict().items()}
    ours_dtypes = {k: v.dtype for k, v in ours.state_dict().items()}
    for src, dst in ours.load_report.renamed.items():
        assert ours_dtypes[dst] == theirs[src], (dst, ours_dtypes[dst], theirs[src])
    assert {theirs[k] for k in theirs} == {torch.float32, torch.bfloat16}  # a real mix
    batch = model_batch(seed=8)
    noise = torch.randn(B, tiny_sizes.chunk, 32, generator=torch.Generator().manual_seed(9))
    with torch.no_grad():
        lr_chunk = lerobot_policy.predict_action_chunk(batch, noise=noise)
        chunk = ours.predict_action_chunk(batch, noise=noise)
    assert chunk.dtype == torch.float32
    scale = float(lr_chunk.abs().max())
    print(f"bf16 sampled chunk: max diff {_max_diff(lr_chunk, chunk):.2e} of max |a| {scale:.2f}")
    assert _max_diff(lr_chunk, chunk) <= 0.01 * scale, (_max_diff(lr_chunk, chunk), scale)


def test_end_to_end_raw_frames_to_actions_equal_lerobots(
    lerobot_checkpoint,
    gemma_like_tokenizer_dir,
    policy_stats,
    matching_config,
    raw_batch,
    tiny_sizes,
) -> None:
    """Raw frames, state and task through each side's own pre-processor, policy and
    post-processor (LeRobot: make_pi05_pre_post_processors + PI05Policy) give the same actions."""
    from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors

    from dexroam_train.policies.pi05.processor_pi05 import make_dexroam_pi05_pre_post_processors

    lerobot_policy, path = lerobot_checkpoint
    st = policy_stats(seed=11)
    st[layout.ACTION_KEY] = {
        k: v if k == "count" else v[:32] for k, v in st[layout.ACTION_KEY].items()
    }
    lr_cfg = lerobot_policy.config
    lr_cfg.text_tokenizer_name, lr_cfg.tokenizer_max_length = str(gemma_like_tokenizer_dir), 200
    lr_pre, lr_post = make_pi05_pre_post_processors(lr_cfg, dataset_stats=st)
    cfg = matching_config(
        pretrained_weights_path=str(path),
        tokenizer_path=str(gemma_like_tokenizer_dir),
        tokenizer_max_length=200,
    )
    ours = DexroamPi05Policy(cfg).eval()
    pre, post = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=st)
    raw = raw_batch(batch_size=B, horizon=tiny_sizes.chunk, seed=12)
    raw["task"] = ["open the drawer and put the bottle inside", "wipe_the table"]
    obs = {k: v for k, v in raw.items() if k.startswith("observation.") or k == "task"}
    noise = torch.randn(B, tiny_sizes.chunk, 32, generator=torch.Generator().manual_seed(13))
    with torch.no_grad():
        theirs = lr_post(lerobot_policy.predict_action_chunk(lr_pre(dict(obs)), noise=noise))
        mine = post(ours.predict_action_chunk(pre(dict(obs)), noise=noise))
    assert mine.shape == theirs.shape == (B, tiny_sizes.chunk, 32)
    print(
        f"end to end: max diff {_max_diff(mine, theirs):.2e} of max |a| {float(theirs.abs().max()):.2f}"
    )
    assert _max_diff(mine, theirs) <= TOL * max(1.0, float(theirs.abs().max()))
