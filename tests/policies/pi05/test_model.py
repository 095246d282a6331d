"""pi0.5-style policy: training, sampling, attention structure, adaRMS init, caching, save/load."""

from __future__ import annotations

import pytest
import torch

from dexroam_train.core import layout
from dexroam_train.policies.common import flow_matching as fm
from dexroam_train.policies.pi05.backbone import AdaRMSNorm, make_att_2d_masks
from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

pytestmark = pytest.mark.usefixtures("single_thread")


@pytest.fixture(scope="module")
def prepared(raw_batch):
    """Factory `prepared(policy, pre, **raw_batch_kw)`: a pre-processed batch at the policy's
    chunk size."""

    def prepared(policy, pre, **kw):
        return pre(raw_batch(horizon=policy.config.chunk_size, **kw))

    return prepared


def test_forward_backward_reaches_every_parameter(tiny_pi05_policy, prepared) -> None:
    policy, pre, _ = tiny_pi05_policy()
    batch = prepared(policy, pre)
    loss, info = policy.forward(batch)
    assert loss.ndim == 0 and torch.isfinite(loss) and info["loss"] == float(loss.detach())
    loss.backward()
    # every trainable parameter gets a gradient (so DDP needs no find_unused_parameters) ...
    no_grad = {n for n, p in policy.named_parameters() if p.requires_grad and p.grad is None}
    assert no_grad == set()
    # ... and the only frozen ones are the VLM's last-layer query/output path (q_proj, o_proj,
    # MLP, norms), which only feeds the unused prefix output: the actions read the last layer's
    # prefix keys/values, never its output (as in openpi; the policy skips computing it)
    frozen = {n for n, p in policy.named_parameters() if not p.requires_grad}
    assert {id(p) for p in policy.get_optim_params()} == {
        id(p) for p in policy.parameters() if p.requires_grad
    }
    last = f"model.paligemma_with_expert.language_model.layers.{policy.config.vlm_depth - 1}."
    assert frozen == {
        last + "self_attn.q_proj.weight",
        last + "self_attn.o_proj.weight",
        last + "post_attention_layernorm.weight",
        last + "mlp.gate_proj.weight",
        last + "mlp.up_proj.weight",
        last + "mlp.down_proj.weight",
        "model.paligemma_with_expert.language_model.norm.weight",
    }
    # the zero-initialized adaRMS gates still get gradient (adaLN-Zero opens from the gate)
    ada = [m for m in policy.modules() if isinstance(m, AdaRMSNorm)]
    assert any(float(m.dense.bias.grad.abs().sum()) > 0 for m in ada)


def test_overfitting_one_batch_drives_loss_down(tiny_pi05_policy, prepared) -> None:
    policy, pre, _ = tiny_pi05_policy(seed=1)
    batch = prepared(policy, pre)
    images, image_masks, tokens, token_masks = policy._inputs(batch)
    actions = batch[layout.ACTION_KEY]
    g = torch.Generator().manual_seed(0)
    noise = torch.randn(actions.shape, generator=g)
    time = fm.sample_time_pi05(actions.shape[0], generator=g)

    def fixed_loss() -> float:
        with torch.no_grad():
            v, u = policy.model(
                images, image_masks, tokens, token_masks, actions, noise=noise, time=time
            )
        return float(((v - u) ** 2).mean())

    before = fixed_loss()
    opt = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    policy.train()
    for step in range(40):
        if step % 2:  # the policy's own loss (fresh noise and time)
            loss, _ = policy.forward(batch)
        else:  # the same noisy sample every time: true overfitting of one batch
            v, u = policy.model(
                images, image_masks, tokens, token_masks, actions, noise=noise, time=time
            )
            loss = ((v - u) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = fixed_loss()
    assert after < 0.3 * before, (before, after)


def test_padded_action_steps_are_masked_in_the_loss(tiny_pi05_policy, prepared) -> None:
    policy, pre, _ = tiny_pi05_policy()
    batch = prepared(policy, pre)
    batch["action_is_pad"][:, 4:] = True
    torch.manual_seed(3)
    loss_a, _ = policy.forward(batch)
    changed = dict(batch)
    changed[layout.ACTION_KEY] = batch[layout.ACTION_KEY].clone()
    changed[layout.ACTION_KEY][:, 4:] += 100.0  # garbage in the padded steps only
    torch.manual_seed(3)
    loss_b, _ = policy.forward(changed)
    torch.testing.assert_close(loss_a, loss_b)
    changed[layout.ACTION_KEY][:, :4] += 1.0  # a valid step does change it
    torch.manual_seed(3)
    loss_c, _ = policy.forward(changed)
    assert abs(float(loss_c.detach()) - float(loss_a.detach())) > 1e-3
    per_sample, _ = policy.forward(batch, reduction="none")
    assert per_sample.shape == (2,)


def test_sampling_shape_and_seeded_determinism(tiny_pi05_policy, prepared) -> None:
    policy_a, pre, post = tiny_pi05_policy(seed=5)
    policy_b, _, _ = tiny_pi05_policy(seed=5)
    for (na, pa), (nb, pb) in zip(
        policy_a.state_dict().items(), policy_b.state_dict().items(), strict=True
    ):
        assert na == nb and torch.equal(pa, pb)
    batch = prepared(policy_a, pre)
    torch.manual_seed(11)
    chunk_a = policy_a.predict_action_chunk(batch)
    torch.manual_seed(11)
    chunk_b = policy_b.predict_action_chunk(batch)
    assert chunk_a.shape == (2, policy_a.config.chunk_size, layout.ACTION_DIM)
    assert torch.equal(chunk_a, chunk_b)
    torch.manual_seed(12)
    assert not torch.equal(policy_a.predict_action_chunk(batch), chunk_a)  # noise matters
    torch.manual_seed(11)
    loss_a, _ = policy_a.forward(batch)
    torch.manual_seed(11)
    loss_b, _ = policy_b.forward(batch)
    assert torch.equal(loss_a, loss_b)
    # postprocessor unnormalizes to the dataset's action scale, keeps the shape
    assert post(chunk_a).shape == chunk_a.shape


def test_select_action_uses_the_queue(tiny_pi05_policy, prepared) -> None:
    policy, pre, _ = tiny_pi05_policy(n_action_steps=4)
    batch = prepared(policy, pre)
    torch.manual_seed(0)
    chunk = policy.predict_action_chunk(batch)
    policy.reset()
    torch.manual_seed(0)
    steps = [policy.select_action(batch) for _ in range(4)]
    for k, action in enumerate(steps):
        assert action.shape == (2, layout.ACTION_DIM)
        torch.testing.assert_close(action, chunk[:, k])
    assert len(policy._action_queue) == 0


def test_block_mask_prefix_cannot_see_actions() -> None:
    pad = torch.tensor([[True] * 5 + [False] * 2 + [True] * 3])  # 7 prefix (2 padded), 3 actions
    ar = torch.tensor([[False] * 7 + [True, False, False]])
    mask = make_att_2d_masks(pad, ar)[0]
    prefix, suffix = slice(0, 7), slice(7, 10)
    assert not mask[prefix, suffix].any()  # prefix never sees action tokens
    assert mask[suffix, suffix].all()  # actions see each other (bidirectional block)
    assert torch.equal(
        mask[suffix, prefix], pad[0, :7].expand(3, 7)
    )  # and every valid prefix token
    assert mask[:5, :5].all()  # valid prefix is bidirectional
    assert not mask[:5, 5:7].any()  # nobody attends to padding


def _joint_pass(policy, prefix, x_t, t, *, ar_override=None):
    pwe = policy.model.paligemma_with_expert
    embs, pad, ar = prefix
    s_embs, s_pad, s_ar, cond = policy.model.embed_suffix(x_t, t)
    full_pad = torch.cat([pad, s_pad], 1)
    full_ar = torch.cat([ar, s_ar], 1) if ar_override is None else ar_override
    mask = make_att_2d_masks(full_pad, full_ar)
    positions = torch.cumsum(full_pad.long(), 1) - 1
    return pwe(embs, s_embs, mask, positions, adarms_cond=cond, return_kv=True)


def test_prefix_hidden_states_and_kv_ignore_action_inputs(
    tiny_pi05_policy, randomize_adarms, prepared
) -> None:
    policy, pre, _ = tiny_pi05_policy()
    randomize_adarms(policy)
    policy.eval()
    batch = prepared(policy, pre)
    images, image_masks, tokens, token_masks = policy._inputs(batch)
    prefix = policy.model.embed_prefix(images, image_masks, tokens, token_masks)
    n_prefix = prefix[0].shape[1]
    shape = (2, policy.config.chunk_size, layout.ACTION_DIM)
    x1, x2 = torch.randn(shape), 5 * torch.randn(shape)
    t1, t2 = torch.full((2,), 0.9), torch.full((2,), 0.2)
    with torch.no_grad():
        p1, s1, kv1 = _joint_pass(policy, prefix, x1, t1)
        p2, s2, kv2 = _joint_pass(policy, prefix, x2, t2)
        # control: with one bidirectional block the prefix WOULD see the actions
        flat_ar = torch.zeros(2, n_prefix + shape[1], dtype=torch.bool)
        p3, _, _ = _joint_pass(policy, prefix, x2, t2, ar_override=flat_ar)
        p4, _, _ = _joint_pass(policy, prefix, x1, t1, ar_override=flat_ar)
    torch.testing.assert_close(p1, p2, atol=1e-6, rtol=0)
    for (k1, v1), (k2, v2) in zip(kv1, kv2, strict=True):
        torch.testing.assert_close(k1[:, :, :n_prefix], k2[:, :, :n_prefix], atol=1e-6, rtol=0)
        torch.testing.assert_close(v1[:, :, :n_prefix], v2[:, :, :n_prefix], atol=1e-6, rtol=0)
    assert (s1 - s2).abs().max() > 1e-3  # the suffix did change
    assert (p3 - p4).abs().max() > 1e-4  # the test would catch a leaking mask


def test_adarms_modulation_is_identity_at_init(tiny_pi05_policy, raw_batch) -> None:
    policy, _, _ = tiny_pi05_policy()
    norms = [m for m in policy.modules() if isinstance(m, AdaRMSNorm)]
    # 2 per expert layer + the final norm
    assert len(norms) == 2 * policy.config.vlm_depth + 1
    x = torch.randn(3, 7, policy.config.expert_width)
    cond = torch.randn(3, policy.config.expert_width)
    plain = x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + 1e-6)
    for norm in norms:
        assert not norm.dense.weight.any() and not norm.dense.bias.any()
        out, gate = norm(x, cond)
        torch.testing.assert_close(out, plain)
        assert not gate.any()
    # hence every expert layer is the identity on its stream at init (gates 0): the suffix
    # output is the plain-normed action embedding, whatever the prefix says
    policy_pre = tiny_pi05_policy()[1]
    batch = policy_pre(raw_batch(horizon=8))
    prefix = policy.model.embed_prefix(*policy._inputs(batch))
    x_t, t = torch.randn(2, 8, layout.ACTION_DIM), torch.full((2,), 0.5)
    with torch.no_grad():
        _, suffix_out, _ = _joint_pass(policy, prefix, x_t, t)
        tokens = policy.model.embed_suffix(x_t, t)[0]
    expected = tokens * torch.rsqrt(tokens.pow(2).mean(-1, keepdim=True) + 1e-6)
    torch.testing.assert_close(suffix_out, expected, atol=1e-5, rtol=1e-5)


def test_kv_cached_sampling_equals_uncached(tiny_pi05_policy, randomize_adarms, prepared) -> None:
    policy, pre, _ = tiny_pi05_policy()
    randomize_adarms(policy)
    policy.eval()
    batch = prepared(policy, pre)
    batch["observation.language.attention_mask"][1, -10:] = False  # ragged prompts
    inputs = policy._inputs(batch)
    noise = torch.randn(2, policy.config.chunk_size, layout.ACTION_DIM)
    pwe = policy.model.paligemma_with_expert
    passes = []  # (prefix given?, suffix given?) of every backbone pass
    hook = pwe.register_forward_pre_hook(
        lambda _m, args: passes.append((args[0] is not None, args[1] is not None))
    )
    cached = policy.model.sample_actions(*inputs, noise=noise, use_kv_cache=True)
    # the prefix runs once; the 10 Euler steps run the expert alone against its cached keys/values
    assert passes == [(True, False)] + [(False, True)] * policy.config.num_inference_steps
    passes.clear()
    uncached = policy.model.sample_actions(*inputs, noise=noise, use_kv_cache=False)
    assert passes == [(True, True)] * policy.config.num_inference_steps
    hook.remove()
    torch.testing.assert_close(cached, uncached, atol=1e-5, rtol=1e-5)
    # the prefix does condition the actions (so equality is not trivial)
    other = dict(batch)
    other["observation.language.tokens"] = torch.flip(batch["observation.language.tokens"], [0])
    other["observation.language.attention_mask"] = torch.flip(
        batch["observation.language.attention_mask"], [0]
    )
    flipped = policy.model.sample_actions(*policy._inputs(other), noise=noise)
    assert (flipped - cached).abs().max() > 1e-4


def test_save_load_round_trip_gives_identical_actions(
    tmp_path, tiny_pi05_policy, randomize_adarms, raw_batch
) -> None:
    from dexroam_train.policies.common.processing import load_pre_post_processors

    policy, pre, post = tiny_pi05_policy()
    randomize_adarms(policy)
    raw = raw_batch(horizon=8)
    noise = torch.randn(2, 8, layout.ACTION_DIM)
    expected = post(policy.predict_action_chunk(pre(dict(raw)), noise=noise))
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    loaded = DexroamPi05Policy.from_pretrained(tmp_path)
    pre2, post2 = load_pre_post_processors(tmp_path)
    batch2 = pre2(dict(raw))
    torch.testing.assert_close(
        batch2["observation.language.tokens"], pre(dict(raw))["observation.language.tokens"]
    )
    got = post2(loaded.predict_action_chunk(batch2, noise=noise))
    assert torch.equal(got, expected)


def test_gradient_checkpointing_gives_the_same_loss_and_gradients(
    tiny_pi05_policy, randomize_adarms, prepared
) -> None:
    policy_a, pre, _ = tiny_pi05_policy(seed=0)
    policy_b, _, _ = tiny_pi05_policy(seed=0, gradient_checkpointing=True)
    randomize_adarms(policy_a)
    randomize_adarms(policy_b)
    batch = prepared(policy_a, pre)
    torch.manual_seed(0)
    loss_a, _ = policy_a.forward(batch)
    loss_a.backward()
    torch.manual_seed(0)
    loss_b, _ = policy_b.forward(batch)
    loss_b.backward()
    torch.testing.assert_close(loss_a, loss_b)
    for (name, pa), pb in zip(policy_a.named_parameters(), policy_b.parameters(), strict=True):
        if pa.grad is not None:
            torch.testing.assert_close(pa.grad, pb.grad, atol=1e-6, rtol=1e-5, msg=name)


def test_bfloat16_policy_trains_and_samples_with_fp32_norms(tiny_pi05_policy, prepared) -> None:
    policy, pre, _ = tiny_pi05_policy(dtype="bfloat16")
    dtypes = {n: p.dtype for n, p in policy.named_parameters()}
    assert (
        dtypes["model.paligemma_with_expert.expert.layers.0.input_layernorm.dense.weight"]
        == torch.float32
    )
    assert (
        dtypes["model.paligemma_with_expert.language_model.layers.0.input_layernorm.weight"]
        == torch.float32
    )
    assert (
        dtypes["model.paligemma_with_expert.language_model.layers.0.mlp.up_proj.weight"]
        == torch.bfloat16
    )
    # float32 as in LeRobot's pi05: the SigLIP tower, projector and flow-matching heads
    assert dtypes["model.action_in_proj.weight"] == torch.float32
    assert (
        dtypes["model.paligemma_with_expert.vision_tower.embeddings.patch_embedding.weight"]
        == torch.float32
    )
    assert dtypes["model.paligemma_with_expert.multi_modal_projector.weight"] == torch.float32
    assert (
        dtypes["model.paligemma_with_expert.expert.layers.0.self_attn.q_proj.weight"]
        == torch.bfloat16
    )
    batch = prepared(policy, pre)
    loss, _ = policy.forward(batch)
    loss.backward()
    assert loss.dtype == torch.float32 and torch.isfinite(loss)
    chunk = policy.predict_action_chunk(batch)
    assert chunk.dtype == torch.float32 and chunk.shape == (2, 8, layout.ACTION_DIM)
    assert torch.isfinite(chunk).all()


def test_skipping_the_unused_prefix_output_changes_nothing_for_the_actions(
    tiny_pi05_policy, randomize_adarms, prepared
) -> None:
    policy, pre, _ = tiny_pi05_policy()
    randomize_adarms(policy)
    policy.eval()
    batch = prepared(policy, pre)
    prefix = policy.model.embed_prefix(*policy._inputs(batch))
    x_t, t = torch.randn(2, 8, layout.ACTION_DIM), torch.full((2,), 0.7)
    pwe = policy.model.paligemma_with_expert
    s_embs, s_pad, s_ar, cond = policy.model.embed_suffix(x_t, t)
    pad = torch.cat([prefix[1], s_pad], 1)
    mask = make_att_2d_masks(pad, torch.cat([prefix[2], s_ar], 1))
    pos = torch.cumsum(pad.long(), 1) - 1
    with torch.no_grad():
        p_full, s_full, kv_full = pwe(
            prefix[0], s_embs, mask, pos, adarms_cond=cond, return_kv=True
        )
        p_skip, s_skip, kv_skip = pwe(
            prefix[0], s_embs, mask, pos, adarms_cond=cond, return_kv=True, prefix_output=False
        )
    assert p_full is not None and p_skip is None
    torch.testing.assert_close(s_skip, s_full, atol=1e-6, rtol=1e-6)
    for (k1, v1), (k2, v2) in zip(kv_full, kv_skip, strict=True):
        torch.testing.assert_close(k1, k2)
        torch.testing.assert_close(v1, v2)
