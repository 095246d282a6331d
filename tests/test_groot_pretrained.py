"""GR00T-style policy: key maps from Isaac-GR00T N1.5/N1.7 checkpoint layouts (synthetic state
dicts with the real key names at tiny shapes) and real-size parameter counts on the meta device."""

from __future__ import annotations

import torch
from safetensors.torch import save_file
from transformers import Qwen3VLConfig, Qwen3VLForConditionalGeneration, Qwen3VLModel

from dexroam_train.policies.common.pretrained import load_with_key_map
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
from dexroam_train.policies.groot.modeling_groot import DexroamGrootModel, DexroamGrootPolicy
from dexroam_train.policies.groot.pretrained_groot import key_map

N_SLOTS = 32  # GR00T checkpoints carry 32 embodiment slots
GR00T_STATE_DIM, GR00T_ACTION_DIM = 70, 40  # stand-ins for GR00T's padded dims (N1.7: 132)


def _block(sd: dict, prefix: str, dim: int, kv_dim: int, ada: bool) -> None:
    g = torch.randn
    if ada:
        sd[f"{prefix}.norm1.linear.weight"], sd[f"{prefix}.norm1.linear.bias"] = g(2 * dim, dim), g(2 * dim)
    else:
        sd[f"{prefix}.norm1.weight"], sd[f"{prefix}.norm1.bias"] = g(dim), g(dim)
        sd[f"{prefix}.norm3.weight"], sd[f"{prefix}.norm3.bias"] = g(dim), g(dim)
    for name, in_dim in (("to_q", dim), ("to_k", kv_dim), ("to_v", kv_dim)):
        sd[f"{prefix}.attn1.{name}.weight"], sd[f"{prefix}.attn1.{name}.bias"] = g(dim, in_dim), g(dim)
    sd[f"{prefix}.attn1.to_out.0.weight"], sd[f"{prefix}.attn1.to_out.0.bias"] = g(dim, dim), g(dim)
    sd[f"{prefix}.ff.net.0.proj.weight"], sd[f"{prefix}.ff.net.0.proj.bias"] = g(4 * dim, dim), g(4 * dim)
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
    for name, dims in (("state_encoder.layer1", (GR00T_STATE_DIM, hid)), ("state_encoder.layer2", (hid, d)),
                       ("action_encoder.W1", (GR00T_ACTION_DIM, d)), ("action_encoder.W2", (2 * d, d)),
                       ("action_encoder.W3", (d, d)), ("action_decoder.layer1", (hid, hid)),
                       ("action_decoder.layer2", (hid, GR00T_ACTION_DIM))):
        sd[f"{p}.{name}.W"], sd[f"{p}.{name}.b"] = g(N_SLOTS, *dims), g(N_SLOTS, dims[1])
    sd[f"{p}.position_embedding.weight"] = g(cfg.max_seq_len, d)
    if future_tokens:
        sd[f"{p}.future_tokens.weight"] = g(future_tokens, d)
    return sd


def n1d7_state(cfg: DexroamGrootConfig) -> dict:
    """backbone.model = a real Qwen3VLForConditionalGeneration (real key names), here with all 4
    tiny LLM layers although our model keeps select_layer=2 of them."""
    text = dict(cfg.vlm_text_config)
    vlm = Qwen3VLForConditionalGeneration(Qwen3VLConfig(text_config=text, vision_config=cfg.vlm_vision_config))
    sd = {f"backbone.model.{k}": torch.randn_like(v) for k, v in vlm.state_dict().items()}
    sd.update(groot_action_head_state(cfg))
    return sd


def test_n1d7_key_map_report_and_values() -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig(pretrained_embodiment_slots=[31, 30])
    model = DexroamGrootModel(cfg)
    src = n1d7_state(cfg)
    from dexroam_train.policies.groot.pretrained_groot import select_embodiment_slots

    rep = load_with_key_map(model, select_embodiment_slots(src, cfg.pretrained_embodiment_slots), key_map("n1d7"))
    reinit = {k for k, _, _ in rep.reinitialized}
    # the resized 53/56-D projections, each as a whole module (weight and bias), never half pretrained
    assert reinit == {"state_encoder.layer1.weight", "state_encoder.layer1.bias", "action_encoder.w1.weight",
                      "action_encoder.w1.bias", "action_decoder.layer2.weight", "action_decoder.layer2.bias"}
    # fresh init (zeros), although the checkpoint has a same-shape bias there
    assert src["action_head.state_encoder.layer1.b"].abs().sum() > 0
    torch.testing.assert_close(model.state_encoder.layer1.bias, torch.zeros_like(model.state_encoder.layer1.bias))
    assert rep.missing == []  # every tensor of ours was either loaded or re-initialized
    unused = set(rep.unused)
    assert "backbone.model.lm_head.weight" in unused
    assert "backbone.model.model.language_model.norm.weight" in unused
    assert {k for k in unused if ".layers." in k} == {k for k in src if ".language_model.layers.2." in k
                                                      or ".language_model.layers.3." in k}
    assert len(rep.loaded) == len(model.state_dict()) - len(reinit)
    sd = model.state_dict()
    torch.testing.assert_close(sd["dit.blocks.0.attn.k.weight"], src["action_head.model.transformer_blocks.0.attn1.to_k.weight"])
    torch.testing.assert_close(sd["dit.blocks.1.ff.fc1.bias"], src["action_head.model.transformer_blocks.1.ff.net.0.proj.bias"])
    torch.testing.assert_close(sd["vl_adapter.blocks.0.norm2.weight"], src["action_head.vl_self_attention.transformer_blocks.0.norm3.weight"])
    torch.testing.assert_close(sd["dit.out_modulation.weight"], src["action_head.model.proj_out_1.weight"])
    torch.testing.assert_close(sd["state_encoder.layer2.weight"][0], src["action_head.state_encoder.layer2.W"][31])
    torch.testing.assert_close(sd["action_encoder.w2.weight"][1], src["action_head.action_encoder.W2.W"][30])
    torch.testing.assert_close(sd["vlm.language_model.layers.1.mlp.up_proj.weight"],
                               src["backbone.model.model.language_model.layers.1.mlp.up_proj.weight"])
    torch.testing.assert_close(sd["vlm.visual.blocks.0.attn.qkv.weight"], src["backbone.model.model.visual.blocks.0.attn.qkv.weight"])


def test_n1d5_layout_maps_action_head_and_reports_eagle_unused() -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig()
    model = DexroamGrootModel(cfg)
    src = groot_action_head_state(cfg, future_tokens=32)
    src["backbone.eagle_model.language_model.model.layers.0.self_attn.q_proj.weight"] = torch.randn(8, 8)
    src["backbone.eagle_model.vision_model.vision_model.embeddings.patch_embedding.weight"] = torch.randn(8, 3, 2, 2)
    rep = load_with_key_map(model, src, key_map("n1d5"))
    # without slot selection GR00T's 32 slots do not fit our 2: every category tensor re-initialized
    assert {k for k, _, _ in rep.reinitialized} == {
        f"{m}.{w}" for m in ("state_encoder.layer1", "state_encoder.layer2", "action_encoder.w1", "action_encoder.w2",
                             "action_encoder.w3", "action_decoder.layer1", "action_decoder.layer2")
        for w in ("weight", "bias")}
    assert {k for k in rep.unused if k.startswith("backbone.")} == {k for k in src if k.startswith("backbone.")}
    assert "action_head.future_tokens.weight" in rep.unused  # our config has no future tokens
    assert all(k.startswith("vlm.") for k in rep.missing)  # N1.5's Eagle cannot fill a Qwen3-VL
    assert "dit.blocks.3.attn.o.weight" in rep.loaded and "vl_norm.weight" in rep.loaded


def test_policy_loads_local_checkpoint_dir_and_reports(tmp_path) -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig(pretrained_embodiment_slots=[31, 31])
    save_file({k: v.contiguous() for k, v in n1d7_state(cfg).items()}, str(tmp_path / "model.safetensors"))
    policy = DexroamGrootPolicy(DexroamGrootConfig(pretrained_groot_path=str(tmp_path),
                                                   pretrained_embodiment_slots=[31, 31]))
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


def _n(modules) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


def test_real_size_parameter_counts_on_meta_device() -> None:
    cfg = DexroamGrootConfig(preset="n1d7")
    with torch.device("meta"):
        model = DexroamGrootModel(cfg)
        full_vlm = Qwen3VLModel(Qwen3VLConfig(text_config=cfg.vlm_text_config, vision_config=cfg.vlm_vision_config))
    assert next(model.parameters()).device.type == "meta"
    blocks = model.blocks()
    counts = {name: _n(mods) for name, mods in blocks.items()}
    # Qwen3-VL-2B / Cosmos-Reason2-2B: ~2.1B parameters in all (tied embeddings).
    full = _n([full_vlm])
    assert 2.0e9 < full < 2.25e9, full
    t = cfg.vlm_text_config
    h, q_out, kv_out = t["hidden_size"], t["num_attention_heads"] * t["head_dim"], t["num_key_value_heads"] * t["head_dim"]
    per_layer = 2 * h * q_out + 2 * h * kv_out + 3 * h * t["intermediate_size"] + 2 * h + 2 * t["head_dim"]
    # truncated after select_layer=12, and no final norm (features are pre-norm, as GR00T reads them)
    assert counts["llm"] + counts["visual"] == full - (t["num_hidden_layers"] - 12) * per_layer - h
    assert 300e6 < counts["visual"] < 450e6  # the Qwen3-VL-2B vision tower with deepstack mergers
    # Action head (Isaac-GR00T gr00t_n1d7.py: DiT 16 x 32 heads x 48 = 1536, output 1024,
    # cross-attention dim 2048, interleaved self-attention; FF 4x; AdaLayerNorm per block).
    d, dvl, hid, e = 1536, 2048, 1024, 32
    lin = lambda i, o: i * o + o
    block = lambda kv: lin(d, 2 * d) + lin(d, d) + 2 * lin(kv, d) + lin(d, d) + lin(d, 4 * d) + lin(4 * d, d)
    dit = 8 * block(dvl) + 8 * block(d) + lin(256, d) + lin(d, d) + lin(d, 2 * d) + lin(d, hid)
    assert counts["diffusion_model"] == dit
    # the number Isaac-GR00T prints for this DiT ("Total number of DiT parameters: 550386688")
    assert dit == 550_386_688
    adapter = 4 * (4 * lin(dvl, dvl) + lin(dvl, 4 * dvl) + lin(4 * dvl, dvl) + 4 * dvl)
    assert counts["vlln"] == adapter + 2 * dvl  # + the VL LayerNorm
    # Isaac-GR00T's print for N1.5's vl_self_attention: "SelfAttentionTransformer parameters: 201433088"
    assert _n([model.vl_adapter]) == adapter == 201_433_088
    encoders = e * (lin(53, hid) + lin(hid, d)) + e * (lin(56, d) + lin(2 * d, d) + lin(d, d)) \
        + e * (lin(hid, hid) + lin(hid, 56)) + 1024 * d
    assert counts["projector"] == encoders
    head = counts["vlln"] + counts["projector"] + counts["diffusion_model"]
    assert 0.8e9 < head < 1.2e9  # GR00T's ~1B action head (with the N1.5-size VL adapter)
    print({k: f"{v / 1e6:.1f}M" for k, v in counts.items()}, f"full VLM {full / 1e6:.1f}M")
