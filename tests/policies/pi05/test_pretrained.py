"""pi0.5-style policy: lerobot pi05 checkpoint key map (tiny synthetic state dicts) and the
published real-size parameter counts (built on the meta device)."""

from __future__ import annotations

import json
import re

import pytest
import torch
from safetensors.torch import save_file

from dexroam_train.policies.common.pretrained import PretrainedLoadError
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
        mid = (
            "paligemma.model.language_model."
            if layout == "new"
            else "paligemma.language_model.model."
        )
        return pwe + mid + rest
    if k.startswith(pwe + "expert."):
        return pwe + "gemma_expert.model." + k.removeprefix(pwe + "expert.")
    return k  # action_in_proj, action_out_proj, time_mlp_in, time_mlp_out


def synthetic_lerobot_state(
    policy: DexroamPi05Policy, *, action_dim: int = 32, layout: str = "new", prefix: str = ""
) -> dict[str, torch.Tensor]:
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
    head = (
        "paligemma.lm_head.weight" if layout == "new" else "paligemma.language_model.lm_head.weight"
    )
    state[prefix + "paligemma_with_expert." + head] = torch.randn(vocab, width, generator=g)
    state[prefix + "paligemma_with_expert.gemma_expert.lm_head.weight"] = torch.randn(
        vocab, policy.config.expert_width
    )
    state[prefix + "some_future_module.weight"] = torch.zeros(3)
    return state


PROJECTIONS = {
    "model.action_in_proj.weight",
    "model.action_in_proj.bias",
    "model.action_out_proj.weight",
    "model.action_out_proj.bias",
}


@pytest.mark.parametrize(("layout", "prefix"), [("new", ""), ("new", "model."), ("old", "")])
def test_key_map_report_lists_loaded_reinitialized_unused(
    layout: str, prefix: str, tiny_pi05_config
) -> None:
    torch.manual_seed(0)
    policy = DexroamPi05Policy(
        tiny_pi05_config(pretrained_allow_unused=[r"(model\.)?some_future_module\..*"])
    )
    state = synthetic_lerobot_state(policy, layout=layout, prefix=prefix)
    report = load_lerobot_pi05_state(policy, state)

    ours = set(policy.state_dict())
    assert set(report.loaded) == ours - PROJECTIONS
    assert {k for k, _, _ in report.reinitialized} == PROJECTIONS
    shapes = {k: (src, dst) for k, src, dst in report.reinitialized}
    assert shapes["model.action_in_proj.weight"] == (
        (policy.config.expert_width, 32),
        (policy.config.expert_width, 56),
    )
    assert shapes["model.action_out_proj.bias"] == ((32,), (56,))
    heads = sorted(k for k in state if k.endswith("lm_head.weight"))
    assert sorted(report.dropped) == heads  # the text heads, on purpose
    assert sorted(report.unused) == sorted([*heads, prefix + "some_future_module.weight"])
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


def test_strict_load_fails_listing_the_groups_and_copies_nothing(tiny_pi05_config) -> None:
    torch.manual_seed(0)
    policy = DexroamPi05Policy(tiny_pi05_config())
    state = synthetic_lerobot_state(policy)
    for proj in ("gate_proj", "up_proj", "down_proj"):  # one expert MLP the checkpoint lacks
        del state[f"paligemma_with_expert.gemma_expert.model.layers.0.mlp.{proj}.weight"]
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    with pytest.raises(PretrainedLoadError) as err:
        load_lerobot_pi05_state(policy, state)
    text = str(err.value)
    assert "1 checkpoint tensors left unused" in text and "some_future_module.weight" in text
    assert "3 model tensors left at their fresh init" in text
    assert re.search(
        r"model\.paligemma_with_expert\.expert\.layers\.(0|N)\.mlp\.up_proj\.weight", text
    )
    assert "lm_head" not in text  # dropped on purpose, not a failure
    assert all(torch.equal(before[k], v) for k, v in policy.state_dict().items())
    # re-initializing anything the config does not declare fails too
    strict_reinit = DexroamPi05Policy(
        tiny_pi05_config(pretrained_reinit=[], pretrained_allow_unused=[r".*future.*"])
    )
    with pytest.raises(
        PretrainedLoadError, match=r"4 model tensors re-initialized .*\n.*action_in_proj"
    ):
        load_lerobot_pi05_state(strict_reinit, synthetic_lerobot_state(strict_reinit))
    # the config switch relaxes it
    relaxed = DexroamPi05Policy(tiny_pi05_config(pretrained_strict=False))
    report = load_lerobot_pi05_state(relaxed, state)
    assert len(report.missing) == 3 and "some_future_module.weight" in report.unused
    named = DexroamPi05Policy(
        tiny_pi05_config(
            pretrained_allow_unused=[r"some_future_module\..*"],
            pretrained_allow_missing=[r"model\.paligemma_with_expert\.expert\.layers\.0\.mlp\..*"],
        )
    )
    assert len(load_lerobot_pi05_state(named, state).missing) == 3


def test_from_a_56d_checkpoint_a_wrong_shaped_action_projection_fails(tiny_pi05_config) -> None:
    """The default declaration covers the action projections only where the checkpoint's action
    width differs: at 56-D (the project's own checkpoints) another width of the expert side is
    a failure, not a silent re-initialization."""
    torch.manual_seed(0)
    policy = DexroamPi05Policy(tiny_pi05_config(pretrained_allow_unused=[r".*future.*"]))
    state = synthetic_lerobot_state(policy, action_dim=56)
    width = policy.config.expert_width
    state["action_in_proj.weight"] = torch.randn(width + 8, 56)  # 56-D, but another width
    state["action_in_proj.bias"] = torch.randn(width + 8)
    with pytest.raises(PretrainedLoadError, match="does not declare") as err:
        load_lerobot_pi05_state(policy, state)
    text = str(err.value)
    assert f"model.action_in_proj.weight: checkpoint [{width + 8}, 56] vs model [{width}, 56]" in (
        text
    )
    assert "action_out_proj" not in text  # its shapes match: it loads
    # the same corruption in a 32-D checkpoint: the width change does not explain it either
    state32 = synthetic_lerobot_state(policy, action_dim=32)
    state32["action_in_proj.weight"] = torch.randn(width + 8, 32)
    with pytest.raises(PretrainedLoadError, match=r"model\.action_in_proj\.weight"):
        load_lerobot_pi05_state(policy, state32)


def test_pretrained_path_in_config_loads_at_construction(tmp_path, tiny_pi05_config) -> None:
    torch.manual_seed(0)
    donor = DexroamPi05Policy(tiny_pi05_config())
    state = synthetic_lerobot_state(donor, action_dim=56)  # same action size: nothing to re-init
    del state["some_future_module.weight"]  # (strict by default)
    save_file(state, str(tmp_path / "model.safetensors"))
    policy = DexroamPi05Policy(tiny_pi05_config(pretrained_weights_path=str(tmp_path)))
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


def test_tied_embedding_saved_once_under_either_name(tiny_pi05_config) -> None:
    torch.manual_seed(0)
    policy = DexroamPi05Policy(
        tiny_pi05_config(pretrained_allow_unused=[r"some_future_module\..*"])
    )
    embed_src = "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"
    head_src = "paligemma_with_expert.paligemma.lm_head.weight"
    embed_dst = "model.paligemma_with_expert.language_model.embed_tokens.weight"
    emb = policy.model.paligemma_with_expert.language_model.embed_tokens.weight
    # only the lm_head name saved: it is the embedding
    state = synthetic_lerobot_state(policy)
    del state[embed_src]
    report = load_lerobot_pi05_state(policy, state)
    assert torch.equal(emb, state[head_src]) and report.renamed[head_src] == embed_dst
    assert report.missing == [] and head_src not in report.unused
    # only the embedding saved
    state = synthetic_lerobot_state(policy)
    del state[head_src]
    report = load_lerobot_pi05_state(policy, state)
    assert torch.equal(emb, state[embed_src]) and report.missing == []
    # both saved with different values (LeRobot 0.7 unties them and never trains the head): the
    # embedding loads, the head is dropped on purpose
    state = synthetic_lerobot_state(policy)
    assert not torch.equal(state[embed_src], state[head_src])
    report = load_lerobot_pi05_state(policy, state)
    assert torch.equal(emb, state[embed_src]) and head_src in report.dropped


def _count(module: torch.nn.Module, exclude: str | None = None) -> int:
    return sum(
        p.numel() for n, p in module.named_parameters() if not (exclude and re.search(exclude, n))
    )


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
    assert (
        cfg.expert_width,
        cfg.vlm_depth,
        cfg.expert_mlp_dim,
        cfg.num_heads,
        cfg.num_kv_heads,
        cfg.head_dim,
    ) == (
        1024,
        18,
        4096,
        8,
        1,
        256,
    )


def test_key_map_covers_stock_transformers_paligemma_and_gemma_names(tiny_pi05_config) -> None:
    """Key names as lerobot's PaliGemmaWithExpertModel gets them from transformers 4.57 classes
    (PaliGemmaForConditionalGeneration + GemmaForCausalLM; openpi's adaRMS adds `.dense`)."""
    from transformers import (
        GemmaConfig,
        GemmaForCausalLM,
        PaliGemmaConfig,
        PaliGemmaForConditionalGeneration,
    )

    torch.manual_seed(0)
    cfg = tiny_pi05_config()
    policy = DexroamPi05Policy(cfg)
    text = {
        "hidden_size": cfg.vlm_width,
        "intermediate_size": cfg.vlm_mlp_dim,
        "num_hidden_layers": cfg.vlm_depth,
        "num_attention_heads": cfg.num_heads,
        "num_key_value_heads": cfg.num_kv_heads,
        "head_dim": cfg.head_dim,
        "vocab_size": cfg.vocab_size,
    }
    vision = {
        "hidden_size": cfg.vision_width,
        "intermediate_size": cfg.vision_mlp_dim,
        "num_hidden_layers": cfg.vision_depth,
        "num_attention_heads": cfg.vision_num_heads,
        "image_size": cfg.image_size,
        "patch_size": cfg.vision_patch_size,
        "projection_dim": cfg.vlm_width,
        "vision_use_head": False,
    }
    pali = PaliGemmaForConditionalGeneration(
        PaliGemmaConfig(
            text_config=text,
            vision_config=vision,
            vocab_size=cfg.vocab_size,
            projection_dim=cfg.vlm_width,
            hidden_size=cfg.vlm_width,
        )
    )
    expert = GemmaForCausalLM(
        GemmaConfig(
            **{**text, "hidden_size": cfg.expert_width, "intermediate_size": cfg.expert_mlp_dim}
        )
    )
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
    assert all(
        k.endswith(("lm_head.weight", "gemma_expert.model.embed_tokens.weight"))
        for k in report.unused
    ), report.unused


# ---- the real checkpoint layout (names and shapes of lerobot/pi05_base) at real size ----

HEAD = "paligemma_with_expert.paligemma.lm_head.weight"
EXPERT_HEAD = "paligemma_with_expert.gemma_expert.lm_head.weight"
EMBED = "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"


@pytest.fixture(scope="module")
def layout_variant(fixtures_dir):
    """Factory `layout_variant(variant) -> {name: shape}`: the names and shapes of
    lerobot/pi05_base (tests/fixtures/checkpoint_layouts/), as each writer stores them."""
    path = fixtures_dir / "checkpoint_layouts" / "lerobot_pi05_base.json"

    def layout_variant(variant: str) -> dict[str, list[int]]:
        names = json.loads(path.read_text())
        if variant == "model_prefix":  # as lerobot-train writes it
            return {f"model.{k}": v for k, v in names.items()}
        if variant == "tied_once_as_head":  # safetensors kept the lm_head name of the tie
            return {k: v for k, v in names.items() if k != EMBED}
        if variant == "tied_once_as_embed":
            return {k: v for k, v in names.items() if k != HEAD}
        if variant == "model_prefix_tied_once_as_head":
            return {f"model.{k}": v for k, v in names.items() if k != EMBED}
        if variant == "transformers5":  # LeRobot 0.7 on transformers 5: no `vision_model.` level
            return {
                k.replace("vision_tower.vision_model.", "vision_tower."): v
                for k, v in names.items()
            }
        return names

    return layout_variant


@pytest.fixture(scope="module")
def real_policy_on_meta():
    with torch.device("meta"):
        return DexroamPi05Policy(DexroamPi05Config.real())


@pytest.mark.parametrize(
    "variant",
    [
        "bare",
        "model_prefix",
        "tied_once_as_head",
        "tied_once_as_embed",
        "model_prefix_tied_once_as_head",
        "transformers5",
    ],
)
def test_reference_layout_loads_at_real_size_with_the_exact_report(
    real_policy_on_meta, variant: str, layout_variant
) -> None:
    policy = real_policy_on_meta
    names = layout_variant(variant)
    state = {k: torch.empty(shape, device="meta") for k, shape in names.items()}
    report = load_lerobot_pi05_state(policy, state)  # strict: raises on anything undeclared
    prefix = "model." if variant.startswith("model_prefix") else ""
    head_only = variant.endswith("tied_once_as_head")
    ours = set(policy.state_dict())
    assert len(ours) == 813 - 2 and report.missing == []  # all but the two text heads
    assert set(report.loaded) == ours - PROJECTIONS and len(report.loaded) == 807
    assert sorted(report.reinitialized) == sorted(
        [
            ("model.action_in_proj.weight", (1024, 32), (1024, 56)),
            ("model.action_in_proj.bias", (1024,), (1024,)),  # re-initialized with its weight
            ("model.action_out_proj.weight", (32, 1024), (56, 1024)),
            ("model.action_out_proj.bias", (32,), (56,)),
        ]
    )
    heads = [prefix + EXPERT_HEAD] + (
        [] if variant.endswith(("tied_once_as_head", "tied_once_as_embed")) else [prefix + HEAD]
    )
    assert sorted(report.unused) == sorted(report.dropped) == sorted(heads)
    embed_src = prefix + (HEAD if head_only else EMBED)
    assert (
        report.renamed[embed_src]
        == "model.paligemma_with_expert.language_model.embed_tokens.weight"
    )
    # every source name is accounted for exactly once
    reinit_src = {
        "action_in_proj.weight",
        "action_in_proj.bias",
        "action_out_proj.weight",
        "action_out_proj.bias",
    }
    assert set(report.renamed) | set(report.unused) | {prefix + k for k in reinit_src} == set(names)
