"""GR00T-style policy: forward/backward, overfitting, sampling, determinism, frozen parts,
embodiment routing, pad masking, save/load round trip (tiny config, CPU)."""

from __future__ import annotations

import pytest
import torch

from dexroam_train.core import layout
from dexroam_train.policies.common.processing import load_pre_post_processors
from dexroam_train.policies.factory import make_policy_and_processors
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
from dexroam_train.policies.groot.modeling_groot import DexroamGrootPolicy

H = 8  # horizon of the tests (default 32 is checked in the config test)


@pytest.fixture(autouse=True)
def _one_thread():
    # tiny models: several threads on a shared 2-core machine only spin (100x slower)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def raw_batch(raw_batch):
    """The shared raw-batch factory (tests/policies/conftest.py) at this file's horizon H:
    `raw_batch(b=2, **kwargs)`."""
    shared = raw_batch

    def raw_batch(b: int = 2, **kwargs) -> dict:
        return shared(batch_size=b, horizon=H, **kwargs)

    return raw_batch


@pytest.fixture(scope="module")
def make(policy_stats):
    """Factory `make(seed=0, **config_overrides) -> (policy, pre, post)`: a GR00T-style policy
    (CPU, chunk H) for stats of N(0.3, 2.0) samples."""

    def make(seed: int = 0, **overrides):
        torch.manual_seed(seed)
        cfg = DexroamGrootConfig(device="cpu", chunk_size=H, n_action_steps=H, **overrides)
        return make_policy_and_processors(cfg, policy_stats(loc=0.3, scale=2.0))

    return make


def test_config_defaults_and_lerobot_registration() -> None:
    from lerobot.configs.policies import PreTrainedConfig

    cfg = DexroamGrootConfig()
    assert cfg.chunk_size == 32 and cfg.n_action_steps == 32 and cfg.num_inference_steps == 4
    assert cfg.action_delta_indices == list(range(32))
    assert PreTrainedConfig.get_choice_class("dexroam_groot") is DexroamGrootConfig
    assert DexroamGrootConfig(chunk_size=16, n_action_steps=16).chunk_size == 16
    with pytest.raises(TypeError, match="horizon"):  # chunk_size is the one owner of the chunk
        DexroamGrootConfig(horizon=16)
    with pytest.raises(ValueError, match="embodiment"):
        DexroamGrootConfig(embodiment_of_source=[0, 5])


def test_forward_backward_and_frozen_parts_get_no_grad(make, raw_batch) -> None:
    policy, pre, _ = make()
    policy.train()
    loss, info = policy.forward(pre(raw_batch()))
    assert torch.isfinite(loss) and info["loss"] == pytest.approx(loss.item())
    loss.backward()
    named = dict(policy.model.named_parameters())
    vlm = [p for n, p in named.items() if n.startswith("vlm.")]
    assert vlm and all(not p.requires_grad and p.grad is None for p in vlm)
    for prefix in (
        "dit.",
        "state_encoder.",
        "action_encoder.",
        "action_decoder.",
        "vl_adapter.",
        "vl_norm.",
    ):
        params = [p for n, p in named.items() if n.startswith(prefix)]
        assert params and all(p.grad is not None for p in params), prefix
    assert set(map(id, policy.get_optim_params())) == {
        id(p) for p in named.values() if p.requires_grad
    }


def test_fresh_vl_adapter_is_the_identity_and_still_learns(make, raw_batch) -> None:
    """Zero-init residual branches: at init (and after loading an N1.7 checkpoint, which has no
    adapter) the DiT sees the LayerNorm'd VL features unchanged; training opens the branches."""
    policy, pre, _ = make()
    adapter = policy.model.vl_adapter
    assert len(adapter.blocks) >= 1
    x = torch.randn(2, 7, policy.config.backbone_embedding_dim)
    torch.testing.assert_close(adapter(x, key_mask=torch.ones(2, 7, dtype=torch.bool)), x)
    loss, _ = policy.forward(pre(raw_batch()))
    loss.backward()
    assert adapter.blocks[0].attn.o.weight.grad.abs().sum() > 0  # the closed branch gets gradient
    assert adapter.blocks[0].ff.fc2.weight.grad.abs().sum() > 0


def test_tune_flags_freeze_what_they_name(make, raw_batch) -> None:
    policy, pre, _ = make(tune_projector=False, tune_diffusion_model=False, tune_visual=True)
    policy.train()
    loss, _ = policy.forward(pre(raw_batch()))
    loss.backward()
    m = policy.model
    assert all(p.grad is None for p in m.dit.parameters())
    assert all(p.grad is None for p in m.action_decoder.parameters())
    assert all(p.grad is None for p in m.vlm.language_model.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.vlm.visual.parameters())
    assert all(p.grad is not None for p in m.vl_adapter.parameters())
    # frozen modules stay in eval mode under policy.train()
    assert not m.dit.training and m.vl_adapter.training
    # tune_llm: the LLM trains (and leaves no_grad), the vision tower stays frozen
    policy, pre, _ = make(tune_llm=True)
    policy.train()
    loss, _ = policy.forward(pre(raw_batch()))
    loss.backward()
    m = policy.model
    # every LLM tensor but the final norm (kept for the release's layout; features are pre-norm)
    llm = [(n, p) for n, p in m.vlm.language_model.named_parameters()]
    assert (
        all(p.grad is not None for n, p in llm if n != "norm.weight")
        and m.vlm.language_model.training
    )
    assert dict(llm)["norm.weight"].grad is None
    assert all(p.grad is None for p in m.vlm.visual.parameters()) and not m.vlm.visual.training


def test_overfit_one_batch(make, raw_batch) -> None:
    policy, pre, _ = make()
    batch = pre(raw_batch())
    g = torch.Generator().manual_seed(1)
    noise = torch.randn(2, H, layout.ACTION_DIM, generator=g)
    t = torch.tensor([0.3, 0.7])
    opt = torch.optim.Adam(policy.get_optim_params(), lr=2e-3)
    policy.train()
    losses = []
    for _ in range(60):
        loss, _ = policy.forward(batch, noise=noise, t=t)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses[::10]


def test_sampling_shape_determinism_and_select_action_queue(make, raw_batch) -> None:
    policy, pre, post = make()
    batch = pre(raw_batch(b=3))
    torch.manual_seed(5)
    a1 = policy.predict_action_chunk(batch)
    torch.manual_seed(5)
    a2 = policy.predict_action_chunk(batch)
    assert a1.shape == (3, H, layout.ACTION_DIM)
    torch.testing.assert_close(a1, a2)
    out = post(a1)
    assert out.shape == (3, H, layout.ACTION_DIM) and torch.isfinite(out).all()
    # a second policy built with the same seed is the same network
    other, _, _ = make()
    torch.manual_seed(5)
    torch.testing.assert_close(other.predict_action_chunk(batch), a1)
    # the VLM runs once per chunk; the DiT once per Euler step (4)
    calls = {"vlm": 0, "dit": 0}
    hooks = [
        getattr(policy.model, name).register_forward_pre_hook(
            lambda *_a, name=name: calls.__setitem__(name, calls[name] + 1)
        )
        for name in calls
    ]
    policy.predict_action_chunk(batch)
    assert policy.config.num_inference_steps == 4 and calls == {"vlm": 1, "dit": 4}
    for h in hooks:
        h.remove()
    # select_action: one chunk serves n_action_steps calls, in order
    policy.reset()
    noise = torch.randn(3, H, layout.ACTION_DIM)
    chunk = policy.predict_action_chunk(batch, noise=noise)
    first = policy.select_action(batch, noise=noise)
    torch.testing.assert_close(first, chunk[:, 0])
    second = policy.select_action(batch, noise=torch.randn_like(noise))  # from the queue
    torch.testing.assert_close(second, chunk[:, 1])


def test_embodiment_routing_by_source_id(make, raw_batch) -> None:
    noise = torch.randn(2, H, layout.ACTION_DIM)
    for mapping, same in (([0, 1], False), ([0, 0], True)):
        policy, pre, _ = make(embodiment_of_source=mapping)
        robot = policy.predict_action_chunk(pre(raw_batch(source=[0, 0])), noise=noise)
        human = policy.predict_action_chunk(pre(raw_batch(source=[1, 1])), noise=noise)
        # per-source normalization is off here, so only the embodiment weights can differ
        assert torch.allclose(robot, human) == same, mapping


def test_padded_steps_do_not_change_the_loss(make, raw_batch) -> None:
    policy, pre, _ = make()
    policy.eval()
    raw = raw_batch()
    raw["action_is_pad"][:, -3:] = True
    noise = torch.randn(2, H, layout.ACTION_DIM)
    t = torch.tensor([0.4, 0.6])
    l1, _ = policy.forward(pre(raw), noise=noise, t=t)
    raw2 = dict(raw)
    raw2[layout.ACTION_KEY] = raw[layout.ACTION_KEY].clone()
    raw2[layout.ACTION_KEY][:, -3:] = 1e3
    l2, _ = policy.forward(pre(raw2), noise=noise, t=t)
    assert l1.item() == pytest.approx(l2.item(), rel=1e-5)


def test_any_camera_size_is_resized(make, raw_batch) -> None:
    policy, pre, _ = make()
    a = policy.predict_action_chunk(
        pre(raw_batch(hw=(30, 90))), noise=torch.zeros(2, H, layout.ACTION_DIM)
    )
    assert a.shape == (2, H, layout.ACTION_DIM) and torch.isfinite(a).all()


def test_save_load_round_trip_gives_identical_actions(tmp_path, make, raw_batch) -> None:
    policy, pre, post = make(per_source_stats=True)
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    loaded = DexroamGrootPolicy.from_pretrained(tmp_path)
    pre2, post2 = load_pre_post_processors(tmp_path)
    assert loaded.config.per_source_stats and loaded.config.chunk_size == H
    raw = raw_batch(source=[0, 1])
    noise = torch.randn(2, H, layout.ACTION_DIM)
    b1, b2 = pre(raw), pre2(raw)
    torch.testing.assert_close(b1[layout.STATE_KEY], b2[layout.STATE_KEY])
    assert torch.equal(b1["observation.language.tokens"], b2["observation.language.tokens"])
    a1 = post(policy.predict_action_chunk(b1, noise=noise))
    a2 = post2(loaded.predict_action_chunk(b2, noise=noise))
    torch.testing.assert_close(a1, a2, rtol=0, atol=0)


def test_hydra_policy_configs_instantiate() -> None:
    from importlib.resources import files

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    conf = files("dexroam_train.conf") / "policy"
    real = instantiate(OmegaConf.load(str(conf / "groot.yaml")), _convert_="all")
    tiny = instantiate(OmegaConf.load(str(conf / "groot_tiny.yaml")), _convert_="all")
    # the N1.7-3B release's architecture with DexRoam's finetune settings
    assert (
        isinstance(real, DexroamGrootConfig) and real.dit_layers == 32 and real.select_layer == 16
    )
    assert real.vl_self_attention_layers == 4 and real.num_embodiments == 32
    assert (real.max_state_dim, real.max_action_dim, real.model_action_horizon) == (132, 132, 40)
    assert real.embodiment_of_source == [10, 10] and real.state_dropout_prob == 0.2
    assert not real.tune_llm and not real.tune_visual and real.tune_vlln and real.tune_projector
    assert (
        real.normalization_mapping["STATE"] == real.normalization_mapping["ACTION"] == "QUANTILES"
    )
    assert (
        tiny.preset == "tiny"
        and tiny.chunk_size == 32
        and tiny.tokenizer_name == "builtin:tiny-chat"
    )


def test_prompt_is_n1d7_chat_turn_and_tokenizer_must_match_vlm_token_ids(tmp_path) -> None:
    from dexroam_train.policies.common.tokenizer import build_tiny_tokenizer
    from dexroam_train.policies.groot.processor_groot import (
        GrootPromptTokenizerStep,
        formalize_language,
    )

    assert formalize_language("Pick up the CUP, then: place_it!") == "pick up the cup then place_it"
    build_tiny_tokenizer(chat=True).save_pretrained(tmp_path / "tok")
    step = GrootPromptTokenizerStep(tokenizer_name=str(tmp_path / "tok"), tokens_per_image=3)
    assert step.prompt("Pick up the CUP!") == (
        "<|im_start|>user\n"
        + "<|vision_start|>"
        + "<|image_pad|>" * 3
        + "<|vision_end|>"
        + "<|vision_start|>"
        + "<|image_pad|>" * 3
        + "<|vision_end|>"
        + "pick up the cup<|im_end|>\n"
    )
    ids, mask = step.encode(["Pick up the CUP!", "open the drawer and put the bottle inside"])
    # left padding to the longest prompt of the batch; both views' 3 image tokens in each row
    assert ids.shape[1] == int(mask[1].sum()) and mask[0, 0] == 0 and mask[0, -1] == 1
    assert ((ids == 5).sum(dim=1) == 6).all()
    row = ids[0, mask[0].bool()]
    assert row[0] == 7 and (row[row.tolist().index(4) :][:5] == torch.tensor([4, 5, 5, 5, 6])).all()
    with pytest.raises(ValueError, match="do not match"):
        GrootPromptTokenizerStep(tokenizer_name=str(tmp_path / "tok"), image_token_id=151655)


def test_paper_experiment_uses_dexroam_n1d7_finetune_settings(compose_train) -> None:
    from hydra.utils import instantiate

    cfg = compose_train(
        ["+experiment=paper_groot", "data.robot.roots=[/d/robot]", "data.human.roots=[/d/human]"]
    )
    policy = instantiate(cfg.policy, _convert_="all", device="cpu")
    assert (
        policy.preset,
        policy.select_layer,
        policy.dit_layers,
        policy.vl_self_attention_layers,
    ) == ("n1d7", 16, 32, 4)
    assert not policy.tune_llm and not policy.tune_visual and policy.tune_vlln
    assert (
        policy.tune_projector and policy.tune_diffusion_model and policy.state_dropout_prob == 0.2
    )
    assert (
        policy.normalization_mapping["STATE"]
        == policy.normalization_mapping["ACTION"]
        == "QUANTILES"
    )
    assert policy.embodiment_of_source == [10, 10] and policy.num_embodiments == 32
    assert (policy.max_state_dim, policy.max_action_dim, policy.model_action_horizon) == (
        132,
        132,
        40,
    )


def test_normalized_state_and_action_are_clipped_as_n1d7(make, raw_batch) -> None:
    """GR00T's clip_outliers: min-max / quantile-normalized inputs and predictions stay in [-1, 1]."""
    policy, pre, post = make()
    raw = raw_batch()
    raw[layout.STATE_KEY][0, :3] = 1e4  # far outside the stats' range
    raw[layout.ACTION_KEY][1, 0, :3] = -1e4
    batch = pre(raw)
    assert (
        batch[layout.STATE_KEY].abs().max() <= 1.0 and batch[layout.STATE_KEY][0, :3].eq(1.0).all()
    )
    assert batch[layout.ACTION_KEY][1, 0, :3].eq(-1.0).all()
    big = torch.full((1, H, layout.ACTION_DIM), 5.0)
    torch.testing.assert_close(
        post(big), post(torch.ones_like(big))
    )  # clamped before unnormalizing
    _, pre2, _ = make(clip_normalized=False)
    raw = raw_batch()
    raw[layout.STATE_KEY][0, :3] = 1e4
    assert pre2(raw)[layout.STATE_KEY][0, :3].gt(1.0).all()  # clip_normalized=false keeps them
