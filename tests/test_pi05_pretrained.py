"""pi0.5-style policy: lerobot pi05 checkpoint key map (tiny synthetic state dicts) and the
published real-size parameter counts (built on the meta device)."""

from __future__ import annotations

import re

import pytest
import torch
from _pi05_util import single_thread, tiny_config  # noqa: F401  (fixture)
from safetensors.torch import save_file

from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config
from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy
from dexroam_train.policies.pi05.pretrained_pi05 import load_lerobot_pi05_state

pytestmark = pytest.mark.usefixtures("single_thread")


def lerobot_key(ours: str, layout: str = "new") -> str:
    """Written independently of the key map: our state-dict key -> lerobot 0.4.4 pi05 name."""
    k = ours.removeprefix("model.")
    pwe = "paligemma_with_expert."
    if k.startswith(pwe + "vision_tower."):
        rest = k.removeprefix(pwe)
        return pwe + ("paligemma.model." if layout == "new" else "paligemma.") + rest
    if k.startswith(pwe + "multi_modal_projector."):
        leaf = k.rsplit(".", 1)[1]
        mid = "paligemma.model." if layout == "new" else "paligemma."
        return f"{pwe}{mid}multi_modal_projector.linear.{leaf}"
    if k.startswith(pwe + "language_model."):
        rest = k.removeprefix(pwe + "language_model.")
        mid = "paligemma.model.language_model." if layout == "new" else "paligemma.language_model.model."
        return pwe + mid + rest
    if k.startswith(pwe + "expert."):
        return pwe + "gemma_expert.model." + k.removeprefix(pwe + "expert.")
    return k  # action_in_proj, action_out_proj, time_mlp_in, time_mlp_out


def synthetic_lerobot_state(policy: DexroamPi05Policy, *, action_dim: int = 32, layout: str = "new",
                            prefix: str = "") -> dict[str, torch.Tensor]:
    """Tiny lerobot-layout checkpoint: random tensors with our shapes, openpi's 32-D action
    projections, the two text heads, and one key no rule knows."""
    g = torch.Generator().manual_seed(0)
    state = {}
    for key, value in policy.state_dict().items():
        shape = list(value.shape)
        if key == "model.action_in_proj.weight":
            shape = [shape[0], action_dim]
        elif key.startswith("model.action_out_proj."):
            shape = [action_dim, *shape[1:]]
        state[prefix + lerobot_key(key, layout)] = torch.randn(shape, generator=g)
    vocab, width = policy.config.vocab_size, policy.config.vlm_width
    head = "paligemma.lm_head.weight" if layout == "new" else "paligemma.language_model.lm_head.weight"
    state[prefix + "paligemma_with_expert." + head] = torch.randn(vocab, width, generator=g)
    state[prefix + "paligemma_with_expert.gemma_expert.lm_head.weight"] = torch.randn(vocab, policy.config.expert_width)
    state[prefix + "some_future_module.weight"] = torch.zeros(3)
    return state


PROJECTIONS = {
    "model.action_in_proj.weight",
    "model.action_in_proj.bias",
    "model.action_out_proj.weight",
    "model.action_out_proj.bias",
}


@pytest.mark.parametrize(("layout", "prefix"), [("new", ""), ("new", "model."), ("old", "")])
def test_key_map_report_lists_loaded_reinitialized_unused(layout: str, prefix: str) -> None:
    torch.manual_seed(0)
    policy = DexroamPi05Policy(tiny_config())
    state = synthetic_lerobot_state(policy, layout=layout, prefix=prefix)
    report = load_lerobot_pi05_state(policy, state)

    ours = set(policy.state_dict())
    assert set(report.loaded) == ours - PROJECTIONS
    assert {k for k, _, _ in report.reinitialized} == PROJECTIONS
    shapes = {k: (src, dst) for k, src, dst in report.reinitialized}
    assert shapes["model.action_in_proj.weight"] == ((policy.config.expert_width, 32), (policy.config.expert_width, 56))
    assert shapes["model.action_out_proj.bias"] == ((32,), (56,))
    assert sorted(report.unused) == sorted(
        k for k in state if k.endswith("lm_head.weight") or "some_future_module" in k
    )
    assert report.missing == []
    # loaded tensors are the checkpoint's; the projections keep a fresh init (bias included,
    # although its 1024-D shape would have matched: the module is re-initialized as a whole)
    sd = policy.state_dict()
    for src, dst in report.renamed.items():
        assert torch.equal(sd[dst], state[src]), dst
    expert_q = "model.paligemma_with_expert.expert.layers.1.self_attn.q_proj.weight"
    assert torch.equal(sd[expert_q], state[prefix + lerobot_key(expert_q, layout)])
    in_bias = prefix + "action_in_proj.bias"
    assert not torch.equal(sd["model.action_in_proj.bias"], state[in_bias])
    text = report.summary()
    assert "re-initialized model.action_out_proj.weight" in text and "unused" in text


def test_pretrained_path_in_config_loads_at_construction(tmp_path) -> None:
    torch.manual_seed(0)
    donor = DexroamPi05Policy(tiny_config())
    state = synthetic_lerobot_state(donor, action_dim=56)  # same action size: nothing to re-init
    save_file(state, str(tmp_path / "model.safetensors"))
    policy = DexroamPi05Policy(tiny_config(pretrained_weights_path=str(tmp_path)))
    report = policy.load_report
    assert report is not None and report.reinitialized == [] and report.missing == []
    torch.testing.assert_close(policy.model.action_out_proj.weight, state["action_out_proj.weight"])
    # a saved policy does not re-read the lerobot init on from_pretrained (its own weights win)
    with torch.no_grad():
        policy.model.time_mlp_in.bias.add_(1.0)
    policy.save_pretrained(tmp_path / "saved")
    reloaded = DexroamPi05Policy.from_pretrained(tmp_path / "saved")
    assert reloaded.load_report is None
    torch.testing.assert_close(reloaded.model.time_mlp_in.bias, policy.model.time_mlp_in.bias)


def test_tied_embedding_only_checkpoint_uses_lm_head_as_embedding() -> None:
    torch.manual_seed(0)
    policy = DexroamPi05Policy(tiny_config())
    state = synthetic_lerobot_state(policy)
    del state["paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"]
    report = load_lerobot_pi05_state(policy, state)
    emb = policy.model.paligemma_with_expert.language_model.embed_tokens.weight
    assert torch.equal(emb, state["paligemma_with_expert.paligemma.lm_head.weight"])
    assert "model.paligemma_with_expert.language_model.embed_tokens.weight" in report.loaded


def _count(module: torch.nn.Module, exclude: str | None = None) -> int:
    return sum(p.numel() for n, p in module.named_parameters() if not (exclude and re.search(exclude, n)))


def test_real_size_parameter_counts_on_meta_device() -> None:
    with torch.device("meta"):
        policy = DexroamPi05Policy(DexroamPi05Config.real())
    assert all(p.device.type == "meta" for p in policy.parameters())
    pwe = policy.model.paligemma_with_expert
    # SigLIP So400m/14 @224 without the MAP head, as in PaliGemma-3B-pt-224 (transformers'
    # google/paligemma-3b-pt-224 vision tower: 412,442,352; "So400m" ~ 400M class)
    assert _count(pwe.vision_tower) == 412_442_352
    assert _count(pwe.multi_modal_projector) == 1152 * 2048 + 2048
    # Gemma 2B: the Gemma report gives 1,981,884,416 non-embedding parameters; PaliGemma's
    # 257,152-token vocabulary adds 257,152 x 2048 embeddings: ~2.51B in all
    gemma = _count(pwe.language_model)
    emb = pwe.language_model.embed_tokens.weight.numel()
    assert emb == 257_152 * 2048
    assert gemma - emb == 1_981_884_416
    # PaliGemma-3B total ~2.92B (published "3B")
    vlm = _count(pwe.vision_tower) + _count(pwe.multi_modal_projector) + gemma
    assert 2.90e9 < vlm < 2.95e9
    # action expert = openpi gemma_300m ("311M params"), plus adaRMS dense layers
    # (2 per layer + final norm, 1024 -> 3 x 1024)
    ada = _count(pwe.expert) - _count(pwe.expert, exclude=r"\.dense\.")
    assert ada == (2 * 18 + 1) * (1024 * 3072 + 3072)
    expert_core = _count(pwe.expert, exclude=r"\.dense\.")
    assert expert_core == 18 * (1024 * 2048 + 2 * 1024 * 256 + 2048 * 1024 + 3 * 1024 * 4096)
    assert 3.05e8 < expert_core < 3.15e8
    heads = _count(policy.model) - _count(pwe)
    assert heads == (56 * 1024 + 1024) + (1024 * 56 + 56) + 2 * (1024 * 1024 + 1024)
    cfg = policy.config
    assert (cfg.expert_width, cfg.vlm_depth, cfg.expert_mlp_dim, cfg.num_heads, cfg.num_kv_heads, cfg.head_dim) == (
        1024, 18, 4096, 8, 1, 256,
    )


def test_key_map_covers_stock_transformers_paligemma_and_gemma_names() -> None:
    """Key names as lerobot's PaliGemmaWithExpertModel gets them from transformers 4.57 classes
    (PaliGemmaForConditionalGeneration + GemmaForCausalLM; openpi's adaRMS adds `.dense`)."""
    from transformers import (
        GemmaConfig,
        GemmaForCausalLM,
        PaliGemmaConfig,
        PaliGemmaForConditionalGeneration,
    )

    torch.manual_seed(0)
    cfg = tiny_config()
    policy = DexroamPi05Policy(cfg)
    text = dict(hidden_size=cfg.vlm_width, intermediate_size=cfg.vlm_mlp_dim, num_hidden_layers=cfg.vlm_depth,
                num_attention_heads=cfg.num_heads, num_key_value_heads=cfg.num_kv_heads, head_dim=cfg.head_dim,
                vocab_size=cfg.vocab_size)
    vision = dict(hidden_size=cfg.vision_width, intermediate_size=cfg.vision_mlp_dim,
                  num_hidden_layers=cfg.vision_depth, num_attention_heads=cfg.vision_num_heads,
                  image_size=cfg.image_size, patch_size=cfg.vision_patch_size, projection_dim=cfg.vlm_width,
                  vision_use_head=False)
    pali = PaliGemmaForConditionalGeneration(
        PaliGemmaConfig(text_config=text, vision_config=vision, vocab_size=cfg.vocab_size,
                        projection_dim=cfg.vlm_width, hidden_size=cfg.vlm_width)
    )
    expert = GemmaForCausalLM(GemmaConfig(**{**text, "hidden_size": cfg.expert_width,
                                             "intermediate_size": cfg.expert_mlp_dim}))
    state = {f"paligemma_with_expert.paligemma.{k}": v for k, v in pali.state_dict().items()}
    for k, v in expert.state_dict().items():
        if k.endswith("layernorm.weight") or k == "model.norm.weight":  # adaRMS: weight -> dense
            base = k.removesuffix(".weight")
            w = cfg.expert_width
            state[f"paligemma_with_expert.gemma_expert.{base}.dense.weight"] = torch.randn(3 * w, w)
            state[f"paligemma_with_expert.gemma_expert.{base}.dense.bias"] = torch.randn(3 * w)
        else:
            state[f"paligemma_with_expert.gemma_expert.{k}"] = v
    for name in ("action_in_proj", "action_out_proj", "time_mlp_in", "time_mlp_out"):
        for leaf, value in getattr(policy.model, name).state_dict().items():
            state[f"{name}.{leaf}"] = value.clone()
    report = load_lerobot_pi05_state(policy, state)
    assert report.missing == [] and report.reinitialized == []
    assert set(report.loaded) == set(policy.state_dict())
    assert all(k.endswith("lm_head.weight") or k.endswith("gemma_expert.model.embed_tokens.weight")
               for k in report.unused), report.unused
