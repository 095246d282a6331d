"""Fixtures of the pi0.5 tests: LeRobot's own pi0.5 (`lerobot.policies.pi05.PI05Policy`) built at a
tiny size, for the parity tests, and the project's config with the same sizes.

LeRobot fixes the sizes in code, not in its config: `get_gemma_config` knows only the
"gemma_2b" / "gemma_300m" widths, and `PaliGemmaWithExpertModel` writes the PaliGemma vocabulary
(257,152), the SigLIP So400m tower and a 2048-D projector into the transformers configs before
building. `tiny_lerobot_pi05` swaps exactly those size lookups for the project's tiny sizes
while LeRobot's classes are built (the variant table and the two model-class constructors, which
receive LeRobot's config and get the tiny widths written into it first); every forward pass,
mask, norm, attention and Euler step that runs afterwards is LeRobot's and transformers' own
code. Weights are then filled with seeded random values, so that no norm or gate is trivially
zero or one.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import torch

from dexroam_train.core import layout


@dataclass(frozen=True)
class TinySizes:
    """One set of tiny sizes for both models. LeRobot's joint attention reshapes to 8 query
    heads (`1 * 8 * head_dim`), so both streams keep 8 heads; everything else is small."""

    image_size: int = 32
    patch: int = 8
    vision_width: int = 32
    vision_depth: int = 2
    vision_heads: int = 2
    vision_mlp: int = 64
    vlm_width: int = 64
    vlm_mlp: int = 128
    expert_width: int = 32
    expert_mlp: int = 64
    depth: int = 2
    heads: int = 8
    kv_heads: int = 1
    head_dim: int = 8
    vocab: int = 512  # the offline tiny tokenizer's vocabulary
    chunk: int = 8


SIZES = TinySizes()


@contextlib.contextmanager
def _tiny_lerobot_sizes(s: TinySizes) -> Iterator[None]:
    from lerobot.policies.pi05 import modeling_pi05 as mod

    orig_variants, orig_vlm, orig_expert = (
        mod.get_gemma_config,
        mod.PaliGemmaForConditionalGenerationWithPiGemma,
        mod.PiGemmaForCausalLM,
    )

    def variants(name: str):
        width, mlp = {
            "gemma_2b": (s.vlm_width, s.vlm_mlp),
            "gemma_300m": (s.expert_width, s.expert_mlp),
        }[name]
        return mod.GemmaConfig(
            width=width,
            depth=s.depth,
            mlp_dim=mlp,
            num_heads=s.heads,
            num_kv_heads=s.kv_heads,
            head_dim=s.head_dim,
        )

    def vlm(config):
        v = config.vision_config
        v.hidden_size, v.num_hidden_layers, v.num_attention_heads = (
            s.vision_width,
            s.vision_depth,
            s.vision_heads,
        )
        v.intermediate_size, v.patch_size = s.vision_mlp, s.patch
        v.projection_dim = (
            config.text_config.hidden_size
        )  # LeRobot writes 2048 (= Gemma 2B's width)
        config.text_config.vocab_size = s.vocab
        return orig_vlm(config)

    def expert(config):
        config.vocab_size = s.vocab
        return orig_expert(config)

    (
        mod.get_gemma_config,
        mod.PaliGemmaForConditionalGenerationWithPiGemma,
        mod.PiGemmaForCausalLM,
    ) = variants, vlm, expert
    try:
        yield
    finally:
        (
            mod.get_gemma_config,
            mod.PaliGemmaForConditionalGenerationWithPiGemma,
            mod.PiGemmaForCausalLM,
        ) = (orig_variants, orig_vlm, orig_expert)


def _lerobot_features(action_dim: int = 32) -> tuple[dict, dict]:
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {
        k: PolicyFeature(FeatureType.VISUAL, (3, layout.IMAGE_HEIGHT, layout.IMAGE_WIDTH))
        for k in layout.IMAGE_KEYS
    }
    inputs[layout.STATE_KEY] = PolicyFeature(FeatureType.STATE, (layout.STATE_DIM,))
    return inputs, {layout.ACTION_KEY: PolicyFeature(FeatureType.ACTION, (action_dim,))}


@pytest.fixture(scope="session")
def tiny_sizes() -> TinySizes:
    """The `TinySizes` both tiny pi0.5 models are built at (chunk 8, vocabulary 512, ...)."""
    return SIZES


@pytest.fixture(scope="session")
def lerobot_features():
    """Factory `lerobot_features(action_dim=32) -> (input features, output features)`: both
    camera views at the layout's image size, the 53-D state, an `action_dim` action."""
    return _lerobot_features


@pytest.fixture(scope="session")
def tiny_lerobot_pi05():
    """Factory `tiny_lerobot_pi05(seed=0, *, empty_cameras=1, dtype=torch.float32, s=SIZES)`:
    LeRobot's PI05Policy (CPU) at tiny sizes with seeded random weights."""
    from lerobot.policies.pi05 import modeling_pi05 as lerobot_pi05
    from lerobot.policies.pi05.configuration_pi05 import PI05Config

    def tiny_lerobot_pi05(
        seed: int = 0,
        *,
        empty_cameras: int = 1,
        dtype: torch.dtype = torch.float32,
        s: TinySizes = SIZES,
    ):
        inputs, outputs = _lerobot_features()
        cfg = PI05Config(
            device="cpu",
            image_resolution=(s.image_size, s.image_size),
            chunk_size=s.chunk,
            n_action_steps=s.chunk,
            empty_cameras=empty_cameras,
            input_features=inputs,
            output_features=outputs,
            dtype=dtype,
        )
        with _tiny_lerobot_sizes(s):
            policy = lerobot_pi05.PI05Policy(cfg)
        g = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for name, p in policy.named_parameters():
                scale = 0.1 if ("norm" in name or p.ndim == 1) else 1.0 / max(p.shape[-1], 1) ** 0.5
                p.copy_(torch.randn(p.shape, generator=g) * scale)
        return policy.eval()

    return tiny_lerobot_pi05


@pytest.fixture(scope="session")
def matching_config():
    """Factory `matching_config(*, action_dim=32, empty_cameras=1, s=SIZES, **overrides)`: the
    project's DexroamPi05Config with the same sizes as `tiny_lerobot_pi05` (and LeRobot's action
    width, 32 by default)."""
    from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config

    def matching_config(
        *, action_dim: int = 32, empty_cameras: int = 1, s: TinySizes = SIZES, **overrides
    ) -> DexroamPi05Config:
        inputs, outputs = _lerobot_features(action_dim)
        kw = {
            "image_size": s.image_size,
            "vision_patch_size": s.patch,
            "vision_width": s.vision_width,
            "vision_depth": s.vision_depth,
            "vision_mlp_dim": s.vision_mlp,
            "vision_num_heads": s.vision_heads,
            "vlm_width": s.vlm_width,
            "vlm_depth": s.depth,
            "vlm_mlp_dim": s.vlm_mlp,
            "num_heads": s.heads,
            "num_kv_heads": s.kv_heads,
            "head_dim": s.head_dim,
            "vocab_size": s.vocab,
            "expert_width": s.expert_width,
            "expert_mlp_dim": s.expert_mlp,
            "chunk_size": s.chunk,
            "n_action_steps": s.chunk,
            "device": "cpu",
            "empty_cameras": empty_cameras,
            "input_features": inputs,
            "output_features": outputs,
        }
        kw.update(overrides)
        return DexroamPi05Config.tiny(**kw)

    return matching_config
