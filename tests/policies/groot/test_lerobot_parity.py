"""dexroam_groot against LeRobot 0.7's own `groot` (its self-contained GR00T N1.7: Qwen3-VL
backbone, AlternateVLDiT action head), both at a tiny size with random weights, on CPU in float32.

LeRobot's network is built from its classes (GR00TN17 with a tiny Qwen3-VL config written to a
local directory), saved as a base model, loaded by LeRobot's own `GrootPolicy` (its
`base_model_path`) and saved by it as a policy checkpoint (`_groot_model.` prefix, safetensors
keeping the tied embedding / LM head pair once). Ours is initialized from that file through its
public path (`pretrained_groot_path`, strict by default). Both preprocessors run on the same raw
frames and task: LeRobot's pack + Qwen3-VL processor steps (with a local tokenizer carrying the
Qwen-VL chat template and a local Qwen2-VL image processor) and ours. Then, for the same inputs:
token ids, image tensors, VL features, velocity at (x_t, t), training loss for the same noise and
time, and the sampled chunk for the same noise agree to 1e-5 at LeRobot's padded 132-D size; at
56-D only the three re-initialized projections differ.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from lerobot.policies.common.flow_matching import sample_beta, sample_noise
from lerobot.policies.groot.groot_n1_7 import GR00TN17, GR00TN17Config
from lerobot.policies.groot.processor_groot import GrootN17PackInputsStep, GrootN17VLMEncodeStep
from lerobot.processor import PolicyProcessorPipeline
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.policies.groot.configuration_groot import GrootConfig
from lerobot.policies.groot.modeling_groot import GrootPolicy
from safetensors.torch import load_file
from transformers import Qwen2VLImageProcessor, Qwen3VLConfig, Qwen3VLVideoProcessor

from dexroam_train.core import layout
from dexroam_train.policies.common.tokenizer import build_tiny_tokenizer
from dexroam_train.policies.factory import make_policy_and_processors
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
from dexroam_train.policies.groot.modeling_groot import DexroamGrootModel

H = 8  # chunk = LeRobot's model action horizon here
SLOTS, WIDTH, NEW_EMBODIMENT = 32, 132, 10
ATOL = 1e-5
MEASURED: dict[str, float] = {}


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def ours_config(tmp: Path, **overrides) -> DexroamGrootConfig:
    kw = {
        "device": "cpu",
        "chunk_size": H,
        "n_action_steps": H,
        "num_embodiments": SLOTS,
        "max_state_dim": WIDTH,
        "max_action_dim": WIDTH,
        "embodiment_of_source": [NEW_EMBODIMENT] * 2,
        "tokenizer_name": str(tmp / "vlm"),
        "dropout": 0.2,  # the release's (LeRobot's config below has it too)
    }
    kw.update(overrides)
    return DexroamGrootConfig(**kw)


def write_backbone_dir(path: Path, cfg: DexroamGrootConfig) -> None:
    """A local Qwen3-VL 'model' directory: config (tiny), tokenizer with the Qwen-VL chat
    template, image/video processors (patch 8, merge 2, mean = std = 0.5 as Qwen3-VL)."""
    Qwen3VLConfig(
        text_config=dict(cfg.vlm_text_config),
        vision_config=dict(cfg.vlm_vision_config),
        image_token_id=cfg.image_token_id,
        video_token_id=9,
        vision_start_token_id=cfg.vision_start_token_id,
        vision_end_token_id=cfg.vision_end_token_id,
        tie_word_embeddings=True,
    ).save_pretrained(path)
    build_tiny_tokenizer(chat=True).save_pretrained(path)
    v = cfg.vlm_vision_config
    common = {
        "patch_size": v["patch_size"],
        "merge_size": v["spatial_merge_size"],
        "temporal_patch_size": v["temporal_patch_size"],
        "image_mean": [0.5] * 3,
        "image_std": [0.5] * 3,
    }
    Qwen2VLImageProcessor(
        size={"shortest_edge": 16 * 16, "longest_edge": 256 * 256}, **common
    ).save_pretrained(path)
    Qwen3VLVideoProcessor(
        size={"shortest_edge": 16 * 16, "longest_edge": 256 * 256}, **common
    ).save_pretrained(path)


def lerobot_network(cfg: DexroamGrootConfig, backbone_dir: Path) -> GR00TN17:
    """LeRobot's GR00T N1.7 at our tiny sizes (its release layout otherwise)."""
    n17 = GR00TN17Config(
        model_name=str(backbone_dir),
        backbone_model_type="qwen",
        select_layer=cfg.select_layer,
        backbone_embedding_dim=cfg.backbone_embedding_dim,
        hidden_size=cfg.hidden_size,
        input_embedding_dim=cfg.input_embedding_dim,
        max_state_dim=WIDTH,
        max_action_dim=WIDTH,
        action_horizon=H,
        max_num_embodiments=SLOTS,
        model_dtype="float32",
        dtype="float32",
        diffusion_model_cfg={
            "positional_embeddings": None,
            "num_layers": cfg.dit_layers,
            "num_attention_heads": cfg.dit_heads,
            "attention_head_dim": cfg.dit_head_dim,
            "norm_type": "ada_norm",
            "dropout": 0.2,
            "final_dropout": True,
            "output_dim": cfg.hidden_size,
            "interleave_self_attention": True,
        },
        vl_self_attention_cfg={
            "positional_embeddings": None,
            "num_layers": cfg.vl_self_attention_layers,
            "num_attention_heads": cfg.vl_self_attention_heads,
            "attention_head_dim": cfg.vl_self_attention_head_dim,
            "dropout": 0.2,
            "final_dropout": True,
        },
    )
    return GR00TN17(n17, load_backbone_weights=False).eval()


def lerobot_policy_checkpoint(network: GR00TN17, tmp: Path) -> tuple[Path, GR00TN17]:
    """LeRobot's GrootPolicy built on `network` saved as a base model, then saved by the policy:
    -> (its policy checkpoint directory, the policy's network in eval mode)."""
    network.save_pretrained(tmp / "lerobot_base")
    features = {k: PolicyFeature(FeatureType.VISUAL, (3, 48, 64)) for k in layout.IMAGE_KEYS}
    features[layout.STATE_KEY] = PolicyFeature(FeatureType.STATE, (layout.STATE_DIM,))
    config = GrootConfig(
        base_model_path=str(tmp / "lerobot_base"),
        input_features=features,
        chunk_size=H,
        n_action_steps=H,
        output_features={
            layout.ACTION_KEY: PolicyFeature(FeatureType.ACTION, (layout.ACTION_DIM,))
        },
        device="cpu",
    )
    policy = GrootPolicy(config)
    policy.save_pretrained(tmp / "lerobot_policy")
    return tmp / "lerobot_policy", policy._groot_model.eval()


def lerobot_pipeline(backbone_dir: Path, cfg: DexroamGrootConfig) -> PolicyProcessorPipeline:
    """LeRobot's own N1.7 pack + Qwen3-VL encode steps (normalization is ours, done before)."""
    pack = GrootN17PackInputsStep(
        action_horizon=H,
        valid_action_horizon=H,
        max_state_dim=WIDTH,
        max_action_dim=WIDTH,
        normalize_min_max=False,
        stats=None,
    )
    encode = GrootN17VLMEncodeStep(
        model_name=str(backbone_dir),
        image_target_size=list(cfg.image_size),
        image_crop_size=list(cfg.image_crop_size),
        device="cpu",
    )
    return PolicyProcessorPipeline(steps=[pack, encode])


@pytest.fixture(scope="module")
def setup(tmp_path_factory, raw_batch, policy_stats):
    tmp = tmp_path_factory.mktemp("groot_parity")
    torch.manual_seed(0)
    base = ours_config(tmp)
    write_backbone_dir(tmp / "vlm", base)
    network = lerobot_network(base, tmp / "vlm")
    with torch.no_grad():  # random, non-trivial values everywhere (LayerNorms, biases, zero inits)
        for p in network.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    built = {k: v.clone() for k, v in network.state_dict().items()}
    ckpt_dir, network = lerobot_policy_checkpoint(network, tmp)
    assert all(
        torch.equal(v, built[k]) for k, v in network.state_dict().items()
    )  # LeRobot's own round trip
    ckpt = ckpt_dir / "model.safetensors"
    torch.manual_seed(1)
    policy, pre, _ = make_policy_and_processors(
        ours_config(tmp, pretrained_groot_path=str(ckpt)), policy_stats(loc=0.3, scale=2.0)
    )
    policy.eval()
    raw = raw_batch(batch_size=2, horizon=H, hw=(48, 64), seed=3)
    raw["task"] = ["Pick up the CUP, then place it on the table!", "open the drawer"]
    ours = pre(dict(raw))
    # LeRobot's pipeline on the same frames and task, with our normalized state and action
    lr_raw = {k: raw[k] for k in layout.IMAGE_KEYS}
    lr_raw.update(
        {
            layout.STATE_KEY: ours[layout.STATE_KEY],
            "action": ours[layout.ACTION_KEY],
            "task": raw["task"],
        }
    )
    lr = lerobot_pipeline(tmp / "vlm", base)(lr_raw)
    inputs = {
        k: lr[k]
        for k in (
            "state",
            "action",
            "action_mask",
            "embodiment_id",
            "input_ids",
            "attention_mask",
            "pixel_values",
            "image_grid_thw",
        )
    }
    inputs["embodiment_id"] = torch.full((2,), NEW_EMBODIMENT, dtype=torch.long)
    return {
        "tmp": tmp,
        "network": network,
        "ckpt": ckpt,
        "policy": policy,
        "ours": ours,
        "inputs": inputs,
    }


def _close(name: str, a: torch.Tensor, b: torch.Tensor, atol: float = ATOL) -> None:
    diff = (a.float() - b.float()).abs().max().item()
    MEASURED[name] = diff
    print(f"{name}: max abs diff {diff:.3g}")
    assert a.shape == b.shape and diff <= atol, (name, diff)


def test_load_report_of_lerobot_checkpoint_is_one_to_one(setup) -> None:
    rep = setup["policy"].load_report["groot"]
    assert rep.unused == [] and rep.missing == [] and rep.reinitialized == [] and rep.dropped == []
    saved = load_file(str(setup["ckpt"]))
    assert all(k.startswith("_groot_model.") for k in saved)
    # the tied embedding / LM head pair was saved once; whichever name it got, it loaded
    tied_names = [k for k in saved if k.endswith(("lm_head.weight", "embed_tokens.weight"))]
    assert len(tied_names) == 1 and "vlm.language_model.embed_tokens.weight" in rep.loaded
    assert len(rep.loaded) == len(setup["policy"].model.state_dict()) == len(saved) + len(rep.tied)


def test_same_token_ids_and_image_tensors(setup) -> None:
    ours, lr = setup["ours"], setup["inputs"]
    assert torch.equal(ours["observation.language.tokens"], lr["input_ids"].long())
    assert torch.equal(ours["observation.language.attention_mask"], lr["attention_mask"].long())
    pixels, grid = setup["policy"].model.pixel_inputs(ours)
    assert torch.equal(grid, lr["image_grid_thw"].long())
    _close("image tensors", pixels, lr["pixel_values"], atol=1e-6)


def _lerobot_vl(setup):
    net = setup["network"]
    backbone_in, action_in = net.prepare_input(dict(setup["inputs"]))
    out = net.action_head.process_backbone_output(net.backbone(backbone_in))
    return out, action_in


@torch.no_grad()
def test_same_vl_features(setup) -> None:
    out, _ = _lerobot_vl(setup)
    vl, mask, image_mask = setup["policy"].model.encode_vl(setup["ours"])
    assert torch.equal(mask, out.backbone_attention_mask) and torch.equal(
        image_mask, out.image_mask
    )
    _close("VL features", vl, out.backbone_features)


@torch.no_grad()
def test_same_velocity_for_same_x_t_and_t(setup) -> None:
    net, model = setup["network"], setup["policy"].model
    head = net.action_head
    out, action_in = _lerobot_vl(setup)
    g = torch.Generator().manual_seed(7)
    x_t = torch.randn(2, H, WIDTH, generator=g)
    tau = torch.tensor([0.3, 0.8125])
    bucket = (tau * 1000).long()
    emb = action_in.embodiment_id
    # LeRobot's action-head modules composed as its denoising step composes them
    state_features = head.state_encoder(action_in.state.view(2, 1, -1), emb)
    act = head.action_encoder(x_t, bucket, emb) + head.position_embedding(
        torch.arange(H)
    ).unsqueeze(0)
    h = head.model(
        hidden_states=torch.cat([state_features, act], 1),
        encoder_hidden_states=out.backbone_features,
        timestep=bucket,
        image_mask=out.image_mask,
        backbone_attention_mask=out.backbone_attention_mask,
    )
    ref = head.action_decoder(h, emb)[:, -H:]
    ours = setup["ours"]
    vl, mask, image_mask = model.encode_vl(ours)
    e = model.embodiment_ids(ours, 2, x_t.device)
    v = model.velocity(x_t, 1.0 - tau, model.encode_state(ours, e), vl, mask, image_mask, e)
    _close("velocity", v, ref)


@torch.no_grad()
def test_same_training_loss_for_same_noise_and_time(setup) -> None:
    net, policy = setup["network"], setup["policy"]
    inputs = setup["inputs"]
    for seed in (11, 12):
        torch.manual_seed(seed)
        ref = net(dict(inputs))["loss"]
        # LeRobot's head draws noise, then u ~ Beta(1.5, 1), tau = (1 - u) * 0.999: redraw them
        torch.manual_seed(seed)
        noise = sample_noise(inputs["action"].shape, "cpu", dtype=torch.float32)
        tau = (1 - sample_beta(1.5, 1.0, 2, "cpu", dtype=torch.float32)) * 0.999
        t = 1.0 - tau  # our convention
        assert torch.equal(((1.0 - t) * 1000).long(), (tau * 1000).long())  # same time buckets
        loss, _ = policy.forward(setup["ours"], noise=noise, t=t)
        _close(f"training loss (seed {seed})", loss, ref)
        assert ref.item() > 0.1  # a real loss, not a degenerate zero


@torch.no_grad()
def test_same_sampled_chunk_for_same_noise(setup) -> None:
    net, policy = setup["network"], setup["policy"]
    noise = torch.randn(2, H, WIDTH, generator=torch.Generator().manual_seed(5))
    inference = {k: v for k, v in setup["inputs"].items() if k not in ("action", "action_mask")}
    ref = net.get_action(inference, noise=noise)["action_pred"]
    full = policy.model.sample(setup["ours"], noise=noise, full=True)
    _close("sampled chunk (132-D)", full, ref)
    torch.manual_seed(6)  # nothing passed in: one seed, the same noise drawn, the same chunk
    drawn_ref = net.get_action(inference)["action_pred"]
    torch.manual_seed(6)
    _close(
        "sampled chunk, noise drawn from one seed",
        policy.model.sample(setup["ours"], full=True),
        drawn_ref,
    )
    chunk = policy.predict_action_chunk(setup["ours"], noise=noise)
    assert chunk.shape == (2, H, layout.ACTION_DIM)
    torch.testing.assert_close(chunk, full[:, :, : layout.ACTION_DIM], rtol=0, atol=0)


@torch.no_grad()
def test_at_56d_only_the_reinitialized_projections_differ(setup, policy_stats) -> None:
    cfg = ours_config(
        setup["tmp"],
        max_state_dim=layout.STATE_DIM,
        max_action_dim=layout.ACTION_DIM,
        pretrained_groot_path=str(setup["ckpt"].parent),
    )
    torch.manual_seed(2)
    policy, _, _ = make_policy_and_processors(cfg, policy_stats(loc=0.3, scale=2.0))
    rep = policy.load_report["groot"]
    reinit = {k for k, _, _ in rep.reinitialized}
    assert reinit == {
        f"{m}.{w}"
        for m in ("state_encoder.layer1", "action_encoder.w1", "action_decoder.layer2")
        for w in ("weight", "bias")
    }
    assert rep.unused == [] and rep.missing == []
    wide = setup["policy"].model.state_dict()
    for key, value in policy.model.state_dict().items():
        if key not in reinit:
            assert torch.equal(value, wide[key]), key
    policy.eval()
    vl, _, _ = policy.model.encode_vl(setup["ours"])
    vl_wide, _, _ = setup["policy"].model.encode_vl(setup["ours"])
    assert torch.equal(vl, vl_wide)
    assert isinstance(policy.model, DexroamGrootModel)
    assert policy.model.state_encoder.layer1.weight.shape == (
        SLOTS,
        layout.STATE_DIM,
        cfg.hidden_size,
    )


@torch.no_grad()
def test_dit_dropout_in_training_mode_is_drawn_as_the_release(setup) -> None:
    """Same seed, same dropout masks: the DiT's dropouts sit where the release's diffusers
    blocks have them (attention output twice, MLP after activation and output)."""
    net, model = setup["network"], setup["policy"].model
    head = net.action_head
    out, action_in = _lerobot_vl(setup)
    x = torch.randn(
        2, H + 1, model.config.input_embedding_dim, generator=torch.Generator().manual_seed(9)
    )
    bucket = torch.tensor([100, 700])
    head.model.train()
    model.dit.train()
    try:
        torch.manual_seed(21)
        ref = head.model(
            hidden_states=x,
            encoder_hidden_states=out.backbone_features,
            timestep=bucket,
            image_mask=out.image_mask,
            backbone_attention_mask=out.backbone_attention_mask,
        )
        torch.manual_seed(21)
        ours = model.dit(
            x, out.backbone_features, bucket, out.backbone_attention_mask, out.image_mask
        )
    finally:
        head.model.eval()
        model.dit.eval()
    torch.manual_seed(22)
    other = model.dit.train()(
        x, out.backbone_features, bucket, out.backbone_attention_mask, out.image_mask
    )
    model.dit.eval()
    assert not torch.allclose(other, ours)  # dropout is active
    _close("DiT output in training mode (dropout 0.2)", ours, ref)


def test_same_seed_same_training_loss_in_training_mode(setup) -> None:
    """Nothing passed in: with one seed both draw the same VL-adapter and DiT dropout masks,
    state dropout, noise and time, in the same order (LeRobot's head: state dropout 0.2)."""
    net, policy = setup["network"], setup["policy"]
    assert net.action_head.state_dropout_prob == 0.2
    policy.config.state_dropout_prob = 0.2
    net.train()
    policy.train()
    try:
        losses = []
        for seed in (31, 31, 32):
            torch.manual_seed(seed)
            ref = net(dict(setup["inputs"]))["loss"]
            torch.manual_seed(seed)
            loss, _ = policy.forward(setup["ours"])
            losses.append(loss.item())
            _close(
                f"training-mode loss, seed {seed} (dropouts, state dropout, noise, time drawn)",
                loss,
                ref,
            )
        assert losses[0] == losses[1] != losses[2]
    finally:
        policy.config.state_dropout_prob = 0.0
        net.eval()
        policy.eval()


def test_same_normalized_state_and_action_as_lerobots_pack_step(
    setup, policy_stats, raw_batch
) -> None:
    """Min-max with N1.7's clip_outliers: LeRobot's pack step (normalize_min_max, its default
    clipping) on raw state / action, against our preprocessor, values beyond the stats included."""
    stats = policy_stats(loc=0.3, scale=2.0)
    cfg = ours_config(setup["tmp"])
    _, pre, _ = make_policy_and_processors(cfg, stats)
    raw = raw_batch(batch_size=2, horizon=H, hw=(48, 64), seed=4)
    raw[layout.STATE_KEY][0, :4] = torch.tensor([50.0, -50.0, 1e3, -7.0])  # beyond min/max: clipped
    raw[layout.ACTION_KEY][1, 2, :3] = 40.0
    ours = pre(dict(raw))
    pack = GrootN17PackInputsStep(
        action_horizon=H,
        valid_action_horizon=H,
        max_state_dim=WIDTH,
        max_action_dim=WIDTH,
        normalize_min_max=True,
        stats=stats,
    )
    lr = PolicyProcessorPipeline(steps=[pack])(
        {k: raw[k] for k in (layout.STATE_KEY, "action", "task")}
    )
    _close(
        "normalized state", ours[layout.STATE_KEY], lr["state"][:, 0, : layout.STATE_DIM], atol=1e-6
    )
    _close(
        "normalized action",
        ours[layout.ACTION_KEY],
        lr["action"][..., : layout.ACTION_DIM],
        atol=1e-6,
    )
    assert ours[layout.STATE_KEY][0, :3].abs().eq(1.0).all()
