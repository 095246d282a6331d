"""GR00T-style policy: key maps from Isaac-GR00T N1.7 / LeRobot checkpoint layouts (synthetic state
dicts with the real key names at tiny shapes), strict loading and its config switches, N1.5
refusal, and the released layouts (tests/fixtures/checkpoint_layouts) loaded at real size on the
meta device with their exact reports."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file
from transformers import Qwen3VLConfig, Qwen3VLForConditionalGeneration

from dexroam_train.policies.common.pretrained import PretrainedLoadError
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
from dexroam_train.policies.groot.modeling_groot import DexroamGrootModel, DexroamGrootPolicy
from dexroam_train.policies.groot.pretrained_groot import check_combined, load_groot_state

REINIT = {
    f"{m}.{w}"
    for m in ("state_encoder.layer1", "action_encoder.w1", "action_decoder.layer2")
    for w in ("weight", "bias")
}

N_SLOTS = 32  # GR00T checkpoints carry 32 embodiment slots
GR00T_STATE_DIM, GR00T_ACTION_DIM = 70, 40  # stand-ins for GR00T's padded dims (N1.7: 132)


def _block(sd: dict, prefix: str, dim: int, kv_dim: int, ada: bool) -> None:
    g = torch.randn
    if ada:
        sd[f"{prefix}.norm1.linear.weight"], sd[f"{prefix}.norm1.linear.bias"] = (
            g(2 * dim, dim),
            g(2 * dim),
        )
    else:
        sd[f"{prefix}.norm1.weight"], sd[f"{prefix}.norm1.bias"] = g(dim), g(dim)
        sd[f"{prefix}.norm3.weight"], sd[f"{prefix}.norm3.bias"] = g(dim), g(dim)
    for name, in_dim in (("to_q", dim), ("to_k", kv_dim), ("to_v", kv_dim)):
        sd[f"{prefix}.attn1.{name}.weight"], sd[f"{prefix}.attn1.{name}.bias"] = (
            g(dim, in_dim),
            g(dim),
        )
    sd[f"{prefix}.attn1.to_out.0.weight"], sd[f"{prefix}.attn1.to_out.0.bias"] = g(dim, dim), g(dim)
    sd[f"{prefix}.ff.net.0.proj.weight"], sd[f"{prefix}.ff.net.0.proj.bias"] = (
        g(4 * dim, dim),
        g(4 * dim),
    )
    sd[f"{prefix}.ff.net.2.weight"], sd[f"{prefix}.ff.net.2.bias"] = g(dim, 4 * dim), g(dim)


def groot_action_head_state(cfg: DexroamGrootConfig, future_tokens: int = 0) -> dict:
    """Isaac-GR00T action-head key names (FlowmatchingActionHead / Gr00tN1d7ActionHead)."""
    g = torch.randn
    d, hid, dvl = cfg.input_embedding_dim, cfg.hidden_size, cfg.backbone_embedding_dim
    p = "action_head"
    sd = {f"{p}.vlln.weight": g(dvl), f"{p}.vlln.bias": g(dvl)}
    sd[f"{p}.model.timestep_encoder.timestep_embedder.linear_1.weight"] = g(d, 256)
    sd[f"{p}.model.timestep_encoder.timestep_embedder.linear_1.bias"] = g(d)
    sd[f"{p}.model.timestep_encoder.timestep_embedder.linear_2.weight"] = g(d, d)
    sd[f"{p}.model.timestep_encoder.timestep_embedder.linear_2.bias"] = g(d)
    for i in range(cfg.dit_layers):
        _block(sd, f"{p}.model.transformer_blocks.{i}", d, dvl if i % 2 == 0 else d, ada=True)
    sd[f"{p}.model.proj_out_1.weight"], sd[f"{p}.model.proj_out_1.bias"] = g(2 * d, d), g(2 * d)
    sd[f"{p}.model.proj_out_2.weight"], sd[f"{p}.model.proj_out_2.bias"] = g(hid, d), g(hid)
    for i in range(cfg.vl_self_attention_layers):
        _block(sd, f"{p}.vl_self_attention.transformer_blocks.{i}", dvl, dvl, ada=False)
    for name, dims in (
        ("state_encoder.layer1", (GR00T_STATE_DIM, hid)),
        ("state_encoder.layer2", (hid, d)),
        ("action_encoder.W1", (GR00T_ACTION_DIM, d)),
        ("action_encoder.W2", (2 * d, d)),
        ("action_encoder.W3", (d, d)),
        ("action_decoder.layer1", (hid, hid)),
        ("action_decoder.layer2", (hid, GR00T_ACTION_DIM)),
    ):
        sd[f"{p}.{name}.W"], sd[f"{p}.{name}.b"] = g(N_SLOTS, *dims), g(N_SLOTS, dims[1])
    sd[f"{p}.position_embedding.weight"] = g(cfg.max_seq_len, d)
    if future_tokens:
        sd[f"{p}.future_tokens.weight"] = g(future_tokens, d)
    return sd


def n1d7_state(cfg: DexroamGrootConfig) -> dict:
    """backbone.model = a real Qwen3VLForConditionalGeneration (real key names), here with all 4
    tiny LLM layers although our model keeps select_layer=2 of them."""
    text = dict(cfg.vlm_text_config)
    vlm = Qwen3VLForConditionalGeneration(
        Qwen3VLConfig(text_config=text, vision_config=cfg.vlm_vision_config)
    )
    sd = {f"backbone.model.{k}": torch.randn_like(v) for k, v in vlm.state_dict().items()}
    # Qwen3-VL-2B ties the LM head to the token embeddings
    sd["backbone.model.lm_head.weight"] = sd[
        "backbone.model.model.language_model.embed_tokens.weight"
    ].clone()
    sd.update(groot_action_head_state(cfg))
    return sd


def test_n1d7_key_map_report_and_values() -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig(pretrained_embodiment_slots=[31, 30])
    model = DexroamGrootModel(cfg)
    src = n1d7_state(cfg)
    rep = load_groot_state(model, src, cfg)
    reinit = {k for k, _, _ in rep.reinitialized}
    # the resized 53/56-D projections, each as a whole module (weight and bias), never half pretrained
    assert reinit == REINIT
    # fresh init (zeros), although the checkpoint has a same-shape bias there
    assert src["action_head.state_encoder.layer1.b"].abs().sum() > 0
    torch.testing.assert_close(
        model.state_encoder.layer1.bias, torch.zeros_like(model.state_encoder.layer1.bias)
    )
    assert rep.missing == []  # every tensor of ours was either loaded or re-initialized
    # LLM layers from select_layer (2) up are dropped on purpose; the LM head is the tied embedding
    above = {k for k in src if ".language_model.layers.2." in k or ".language_model.layers.3." in k}
    assert set(rep.dropped) == set(rep.unused) == above
    assert rep.tied == [("backbone.model.lm_head.weight", "vlm.language_model.embed_tokens.weight")]
    assert "vlm.language_model.norm.weight" in rep.loaded
    assert len(rep.loaded) == len(model.state_dict()) - len(reinit)
    check_combined({"groot": rep}, cfg)  # strict: nothing outside the declared sets
    sd = model.state_dict()
    pairs = {
        "dit.blocks.0.attn.k.weight": "action_head.model.transformer_blocks.0.attn1.to_k.weight",
        "dit.blocks.1.ff.fc1.bias": "action_head.model.transformer_blocks.1.ff.net.0.proj.bias",
        "vl_adapter.blocks.0.norm2.weight": "action_head.vl_self_attention.transformer_blocks.0.norm3.weight",
        "dit.out_modulation.weight": "action_head.model.proj_out_1.weight",
        "vlm.language_model.layers.1.mlp.up_proj.weight": "backbone.model.model.language_model.layers.1.mlp.up_proj.weight",
        "vlm.visual.blocks.0.attn.qkv.weight": "backbone.model.model.visual.blocks.0.attn.qkv.weight",
        "vlm.language_model.embed_tokens.weight": "backbone.model.model.language_model.embed_tokens.weight",
    }
    for ours, theirs in pairs.items():
        torch.testing.assert_close(sd[ours], src[theirs])
    torch.testing.assert_close(
        sd["state_encoder.layer2.weight"][0], src["action_head.state_encoder.layer2.W"][31]
    )
    torch.testing.assert_close(
        sd["action_encoder.w2.weight"][1], src["action_head.action_encoder.W2.W"][30]
    )


def _save(tmp_path: Path, state: dict, name: str = "model.safetensors") -> Path:
    path = tmp_path / name
    save_file({k: v.contiguous() for k, v in state.items()}, str(path))
    return path


def test_strict_load_fails_listing_groups_and_the_config_relaxes_it(tmp_path) -> None:
    torch.manual_seed(0)
    src = n1d7_state(DexroamGrootConfig())
    src["action_head.extra_head.weight"] = torch.randn(3, 3)  # nothing of ours takes it
    for key in [k for k in src if k.startswith("action_head.model.transformer_blocks.1.")]:
        del src[key]  # our DiT block 1 keeps its fresh init
    path = _save(tmp_path, src)
    base = {"pretrained_groot_path": str(path), "pretrained_embodiment_slots": [31, 30]}
    with pytest.raises(PretrainedLoadError) as err:
        DexroamGrootPolicy(DexroamGrootConfig(**base))
    text = str(err.value)
    assert "1 checkpoint tensors left unused" in text and "action_head.extra_head.weight" in text
    assert (
        "14 model tensors left at their fresh init" in text
        and "dit.blocks.N.attn.q.weight" not in text
    )
    assert "dit.blocks.1.attn.q.weight" in text and "dit.blocks.1.norm1.linear.bias" in text
    # named patterns relax exactly those groups
    policy = DexroamGrootPolicy(
        DexroamGrootConfig(
            **base,
            pretrained_allow_unused=[r"action_head\.extra_head\..*"],
            pretrained_allow_missing=[r"dit\.blocks\.1\..*"],
        )
    )
    assert "action_head.extra_head.weight" in policy.load_report["groot"].unused
    with pytest.raises(PretrainedLoadError, match="fresh init"):
        DexroamGrootPolicy(
            DexroamGrootConfig(**base, pretrained_allow_unused=[r"action_head\.extra_head\..*"])
        )
    # 32 checkpoint slots onto our 2 without a slot choice: every embodiment tensor would be
    # re-initialized, which the config does not declare
    full = _save(tmp_path, n1d7_state(DexroamGrootConfig()), "full.safetensors")
    with pytest.raises(PretrainedLoadError, match="re-initialized") as err:
        DexroamGrootPolicy(DexroamGrootConfig(pretrained_groot_path=str(full)))
    assert "state_encoder.layer2.weight" in str(err.value) and "checkpoint [32, " in str(err.value)
    # pretrained_strict: false loads anyway (with the report logged)
    loose = DexroamGrootPolicy(DexroamGrootConfig(**base, pretrained_strict=False))
    assert "dit.blocks.1.attn.q.weight" in loose.load_report["groot"].missing


def test_n1d5_checkpoints_are_refused_with_a_clear_error(tmp_path) -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig()
    src = groot_action_head_state(cfg, future_tokens=32)
    src["backbone.eagle_model.language_model.model.layers.0.self_attn.q_proj.weight"] = torch.randn(
        8, 8
    )
    src["backbone.eagle_model.vision_model.vision_model.embeddings.patch_embedding.weight"] = (
        torch.randn(8, 3, 2, 2)
    )
    src["backbone.eagle_model.mlp1.0.weight"] = torch.randn(8, 8)
    model = DexroamGrootModel(cfg)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    with pytest.raises(PretrainedLoadError, match="Eagle 2.5") as err:
        load_groot_state(model, {f"_groot_model.{k}": v for k, v in src.items()}, cfg)
    assert "Eagle 2.5 backbone tensors: 3" in str(err.value) and "not loaded" in str(err.value)
    assert all(
        torch.equal(v, before[k]) for k, v in model.state_dict().items()
    )  # nothing was loaded
    path = str(_save(tmp_path, src))
    for name in ("n1d5", "n1d7", "auto"):  # refused whatever layout the config names, strict or not
        with pytest.raises(PretrainedLoadError, match="Eagle"):
            DexroamGrootPolicy(
                DexroamGrootConfig(
                    pretrained_groot_path=path,
                    pretrained_groot_layout=name,
                    pretrained_strict=False,
                )
            )


@pytest.mark.parametrize("prefix", ["_groot_model.", "model.", ""])
def test_lerobot_prefixes_and_tied_embedding_saved_once(prefix: str) -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig(pretrained_embodiment_slots=[31, 30])
    src = n1d7_state(cfg)
    embed = src.pop(
        "backbone.model.model.language_model.embed_tokens.weight"
    )  # saved once, as lm_head
    src["backbone.model.lm_head.weight"] = embed
    model = DexroamGrootModel(cfg)
    rep = load_groot_state(model, {prefix + k: v for k, v in src.items()}, cfg)
    assert rep.missing == [] and rep.tied == [] and {k for k, _, _ in rep.reinitialized} == REINIT
    torch.testing.assert_close(model.vlm.language_model.embed_tokens.weight, embed)


def test_policy_loads_local_checkpoint_dir_and_reports(tmp_path) -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig(pretrained_embodiment_slots=[31, 31])
    save_file(
        {k: v.contiguous() for k, v in n1d7_state(cfg).items()}, str(tmp_path / "model.safetensors")
    )
    policy = DexroamGrootPolicy(
        DexroamGrootConfig(
            pretrained_groot_path=str(tmp_path), pretrained_embodiment_slots=[31, 31]
        )
    )
    rep = policy.load_report["groot"]
    assert len(rep.reinitialized) == 6 and rep.missing == []
    assert "6 re-initialized" in rep.summary()
    # both sources share slot 31's weights here
    w = policy.model.state_encoder.layer2.weight
    torch.testing.assert_close(w[0], w[1])
    # a finetuned checkpoint loads without the GR00T directory its config still names
    policy.save_pretrained(tmp_path / "finetuned")
    (tmp_path / "model.safetensors").unlink()
    loaded = DexroamGrootPolicy.from_pretrained(tmp_path / "finetuned")
    assert loaded.load_report is None
    torch.testing.assert_close(loaded.model.state_encoder.layer2.weight, w)
    # ... and as a pretrained init of another run (the project's own layout, `model.` prefix)
    again = DexroamGrootPolicy(
        DexroamGrootConfig(pretrained_groot_path=str(tmp_path / "finetuned"))
    )
    assert (
        again.load_report["groot"].missing == [] and again.load_report["groot"].reinitialized == []
    )
    torch.testing.assert_close(again.model.state_encoder.layer2.weight, w)


@pytest.fixture(scope="module")
def meta_state(fixtures_dir):
    """Factory `meta_state(name) -> {name: meta tensor}` of a checkpoint layout recorded in
    tests/fixtures/checkpoint_layouts/ (names and shapes of the real Isaac-GR00T checkpoints)."""

    def meta_state(name: str) -> dict:
        shapes = json.loads((fixtures_dir / "checkpoint_layouts" / name).read_text())
        return {k: torch.empty(v, device="meta") for k, v in shapes.items()}

    return meta_state


def _meta_model(**overrides) -> tuple[DexroamGrootModel, DexroamGrootConfig]:
    cfg = DexroamGrootConfig(preset="n1d7", embodiment_of_source=[10, 10], **overrides)
    with torch.device("meta"):
        return DexroamGrootModel(cfg), cfg


def test_released_n1d7_layout_loads_one_to_one_at_real_size_on_meta(meta_state) -> None:
    state = meta_state("isaac_gr00t_n1d7_3b.json")
    assert len(state) == 1031
    model, cfg = _meta_model()
    assert next(model.parameters()).device.type == "meta"
    rep = load_groot_state(model, state, cfg)
    ours = model.state_dict()
    # every release tensor has its own model tensor of the same shape; the LM head is the tied copy
    assert rep.unused == [] and rep.dropped == [] and rep.missing == [] and rep.reinitialized == []
    assert rep.tied == [("backbone.model.lm_head.weight", "vlm.language_model.embed_tokens.weight")]
    assert len(rep.loaded) == len(ours) == 1030 and len(rep.renamed) == 1030
    assert all(tuple(state[s].shape) == tuple(ours[d].shape) for s, d in rep.renamed.items())
    check_combined({"groot": rep}, cfg)
    # the architecture of the release: 16 LLM layers, 32 DiT blocks, 4 VL self-attention blocks
    assert len(model.vlm.language_model.layers) == 16 and len(model.dit.blocks) == 32
    assert len(model.vl_adapter.blocks) == 4 and model.state_encoder.layer1.weight.shape == (
        32,
        132,
        1024,
    )
    n_params = sum(int(torch.Size(v.shape).numel()) for v in state.values())
    n_ours = sum(p.numel() for p in model.parameters())
    embed = 151936 * 2048
    assert n_params - embed == n_ours  # the tied LM head is the only release tensor we do not store
    # the same layout under LeRobot's `_groot_model.` prefix gives the same report
    rep2 = load_groot_state(model, {f"_groot_model.{k}": v for k, v in state.items()}, cfg)
    assert rep2.loaded == rep.loaded and rep2.tied == rep.tied and rep2.unused == []


def test_released_n1d7_layout_at_native_56d_reinitializes_only_the_projections(meta_state) -> None:
    model, cfg = _meta_model(max_state_dim=53, max_action_dim=56)
    rep = load_groot_state(model, meta_state("isaac_gr00t_n1d7_3b.json"), cfg)
    assert {(k, s, d) for k, s, d in rep.reinitialized} == {
        ("state_encoder.layer1.weight", (32, 132, 1024), (32, 53, 1024)),
        ("state_encoder.layer1.bias", (32, 1024), (32, 1024)),
        ("action_encoder.w1.weight", (32, 132, 1536), (32, 56, 1536)),
        ("action_encoder.w1.bias", (32, 1536), (32, 1536)),
        ("action_decoder.layer2.weight", (32, 1024, 132), (32, 1024, 56)),
        ("action_decoder.layer2.bias", (32, 132), (32, 56)),
    }
    assert rep.unused == [] and rep.missing == [] and len(rep.loaded) == 1030 - 6
    check_combined({"groot": rep}, cfg)  # the documented re-initialized set passes strict loading
    with pytest.raises(PretrainedLoadError, match="does not declare"):
        check_combined({"groot": rep}, DexroamGrootConfig(preset="n1d7", pretrained_reinit=[]))


def _resized(state: dict, key: str, shape: tuple[int, ...]) -> dict:
    """`state` with tensor `key` replaced by one of another shape (same device and dtype)."""
    out = dict(state)
    out[key] = torch.empty(shape, device=state[key].device, dtype=state[key].dtype)
    return out


@pytest.mark.parametrize(
    ("key", "shape", "named"),
    [
        # another hidden size at the release's own 132-D state width
        ("action_head.state_encoder.layer1.W", (32, 132, 512), "state_encoder.layer1.weight"),
        # another hidden size at the release's own 132-D action width
        ("action_head.action_decoder.layer2.W", (32, 512, 132), "action_decoder.layer2.weight"),
        ("action_head.action_encoder.W1.b", (32, 7), "action_encoder.w1.bias"),
    ],
)
def test_at_release_widths_a_wrong_shaped_projection_fails_the_strict_load(
    meta_state, key: str, shape: tuple[int, ...], named: str
) -> None:
    model, cfg = _meta_model()  # 132-D slots, as the release
    assert cfg.pretrained_reinit is None  # the default declaration
    rep = load_groot_state(model, _resized(meta_state("isaac_gr00t_n1d7_3b.json"), key, shape), cfg)
    assert named in {k for k, _, _ in rep.reinitialized}
    with pytest.raises(PretrainedLoadError, match="does not declare") as err:
        check_combined({"groot": rep}, cfg)
    assert f"    {named}: checkpoint [{', '.join(map(str, shape))}]" in str(err.value)


def test_default_reinit_follows_each_slot_width_of_the_checkpoint(meta_state) -> None:
    # the model's state slots differ from the release's (53 vs 132), its action slots do not:
    # the state projection may be re-initialized, a wrong-shaped action projection may not
    model, cfg = _meta_model(max_state_dim=53)
    release = meta_state("isaac_gr00t_n1d7_3b.json")
    rep = load_groot_state(model, release, cfg)
    assert {k for k, _, _ in rep.reinitialized} == {
        "state_encoder.layer1.weight",
        "state_encoder.layer1.bias",
    }
    check_combined({"groot": rep}, cfg)
    bad = _resized(release, "action_head.action_encoder.W1.W", (32, 132, 1000))
    rep = load_groot_state(model, bad, cfg)
    with pytest.raises(PretrainedLoadError, match="does not declare") as err:
        check_combined({"groot": rep}, cfg)
    assert "action_encoder.w1.weight" in str(err.value)
    assert "state_encoder.layer1" not in str(err.value)  # that one a width change explains
    # a width change plus another difference (hidden size) is not explained by the width
    both = _resized(release, "action_head.state_encoder.layer1.W", (32, 132, 512))
    with pytest.raises(PretrainedLoadError, match="state_encoder.layer1.weight"):
        check_combined({"groot": load_groot_state(model, both, cfg)}, cfg)


def test_policy_at_the_checkpoint_widths_refuses_a_wrong_shaped_state_encoder(tmp_path) -> None:
    """Through the policy and a checkpoint file at tiny size: the checkpoint's slots are 53/56-D
    as the model's, so a corrupt `state_encoder.layer1` (another hidden size) fails the load."""
    torch.manual_seed(0)
    cfg = DexroamGrootConfig()  # native 53/56-D slots
    src = n1d7_state(cfg)
    hid, d, p = cfg.hidden_size, cfg.input_embedding_dim, "action_head"
    src[f"{p}.state_encoder.layer1.W"] = torch.randn(N_SLOTS, 53, 7)  # hidden 7: corrupt
    src[f"{p}.action_encoder.W1.W"] = torch.randn(N_SLOTS, 56, d)
    src[f"{p}.action_decoder.layer2.W"] = torch.randn(N_SLOTS, hid, 56)
    src[f"{p}.action_decoder.layer2.b"] = torch.randn(N_SLOTS, 56)
    base = {
        "pretrained_groot_path": str(_save(tmp_path, src)),
        "pretrained_embodiment_slots": [3, 4],
    }
    with pytest.raises(PretrainedLoadError, match="does not declare") as err:
        DexroamGrootPolicy(DexroamGrootConfig(**base))
    assert "state_encoder.layer1.weight: checkpoint [2, 53, 7] vs model [2, 53, 128]" in str(
        err.value
    )
    assert "action_encoder.w1" not in str(err.value)  # its shape matches: loaded
    # an explicit pretrained_reinit is the user's own declaration and applies as written
    explicit = [r"state_encoder\.layer1\.(weight|bias)"]
    DexroamGrootPolicy(DexroamGrootConfig(**base, pretrained_reinit=explicit))
    # wider slots than the checkpoint's: the width change explains the action projections, not
    # the state encoder's other hidden size
    with pytest.raises(PretrainedLoadError, match="does not declare") as err:
        DexroamGrootPolicy(DexroamGrootConfig(**base, max_state_dim=70, max_action_dim=60))
    text = str(err.value)
    assert "state_encoder.layer1.weight: checkpoint [2, 53, 7] vs model [2, 70, 128]" in text
    assert "action_encoder.w1" not in text and "action_decoder.layer2" not in text


def test_released_n1d5_layout_is_refused(meta_state) -> None:
    state = meta_state("isaac_gr00t_n1d5_3b.json")
    assert len(state) == 899
    model = DexroamGrootModel(DexroamGrootConfig())
    with pytest.raises(PretrainedLoadError) as err:
        load_groot_state(
            model, {f"_groot_model.{k}": v for k, v in state.items()}, DexroamGrootConfig()
        )
    eagle = sum(k.startswith("backbone.eagle_model.") for k in state)
    assert eagle == 585  # SigLIP (27 layers + head), Qwen3 cut to 12 layers, mlp1; 314 head tensors
    text = str(err.value)
    assert "Eagle 2.5 backbone tensors: 585 (backbone.eagle_model.vision_model (x448), " in text
    assert "backbone.eagle_model.language_model (x135), backbone.eagle_model.mlp1 (x2))" in text
    assert text.endswith("action head tensors: 314 (not loaded)")


def test_vlm_only_init_is_explicit_and_layers_above_select_layer_are_dropped(tmp_path) -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig()
    vlm = {
        k[len("backbone.model.") :]: v
        for k, v in n1d7_state(cfg).items()
        if k.startswith("backbone.model.")
    }
    path = _save(tmp_path, vlm, "vlm.safetensors")
    with pytest.raises(PretrainedLoadError, match="fresh init") as err:
        DexroamGrootPolicy(DexroamGrootConfig(pretrained_vlm_path=str(path)))
    assert "dit.blocks.N.attn.q.weight (x4)" in str(err.value) and "\n    vlm." not in str(
        err.value
    )
    policy = DexroamGrootPolicy(
        DexroamGrootConfig(pretrained_vlm_path=str(path), pretrained_allow_missing=[r"(?!vlm\.).*"])
    )
    rep = policy.load_report["vlm"]
    assert {k for k in rep.dropped} == {k for k in vlm if ".layers.2." in k or ".layers.3." in k}
    assert all(k.startswith("vlm.") for k in rep.loaded) and not any(
        k.startswith("vlm.") for k in rep.missing
    )
    torch.testing.assert_close(
        policy.model.vlm.language_model.layers[1].mlp.up_proj.weight,
        vlm["model.language_model.layers.1.mlp.up_proj.weight"],
    )


def test_load_with_key_map_strict_api() -> None:
    """The shared loader's strict mode (used by both policies): groups listed, patterns relax."""
    from torch import nn

    from dexroam_train.policies.common.pretrained import load_with_key_map

    model = nn.Sequential(nn.Linear(4, 3), nn.Linear(3, 2))
    src = {
        "a.0.weight": torch.randn(3, 4),
        "a.0.bias": torch.randn(3),
        "a.1.weight": torch.randn(5, 3),
        "a.1.bias": torch.randn(5),
        "head.weight": torch.randn(2, 2),
        "tie.weight": torch.randn(3, 4),
    }
    rules = [
        (r"a\.(\d)\.(weight|bias)", r"\1.\2"),
        (r"tie\.weight", "0.weight"),
        (r"head\..*", None),
    ]
    src["tie.weight"] = src["a.0.weight"].clone()
    with pytest.raises(PretrainedLoadError) as err:
        load_with_key_map(model, src, rules, tied=[r"tie\..*"], strict=True)
    text = str(err.value)
    assert "2 model tensors re-initialized (shape differs) that the config does not declare" in text
    assert (
        "1.weight: checkpoint [5, 3] vs model [2, 3]" in text and "left unused" not in text
    )  # head: dropped
    before = model[0].weight.detach().clone()
    rep = load_with_key_map(
        model, src, rules, tied=[r"tie\..*"], strict=True, expected_reinit=[r"1\..*"]
    )
    assert (
        rep.tied == [("tie.weight", "0.weight")]
        and rep.dropped == ["head.weight"]
        and rep.missing == []
    )
    assert not torch.equal(before, model[0].weight) and torch.equal(
        model[0].weight, src["a.0.weight"]
    )
    src["tie.weight"] = torch.randn(3, 4)  # an untied pair is not silently taken as a tie
    with pytest.raises(ValueError, match="holds other values"):
        load_with_key_map(model, src, rules, tied=[r"tie\..*"])
