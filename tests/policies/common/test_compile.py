"""The compiled sampling step (`compile_sampling=true`, CUDA graphs on GPU) gives the same action
chunks as eager sampling. CPU tests use torch.compile's "aot_eager" backend: the same Dynamo
graph capture and AOTAutograd tracing as inductor, without a C++ build, so they run in seconds."""

from __future__ import annotations

import pytest
import torch

from dexroam_train.core import layout
from dexroam_train.policies.factory import make_policy_and_processors
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig

H = 8


pytestmark = pytest.mark.usefixtures("single_thread")  # tiny models: one thread on the shared cores


def test_groot_compiled_sampling_equals_eager(policy_stats, raw_batch) -> None:
    torch.manual_seed(0)
    cfg = DexroamGrootConfig(device="cpu", chunk_size=H, n_action_steps=H)
    policy, pre, _ = make_policy_and_processors(cfg, policy_stats(loc=0.3, scale=2.0))
    batch = pre(raw_batch(batch_size=2, horizon=H))
    noise = torch.randn(2, H, layout.ACTION_DIM)
    eager = policy.predict_action_chunk(batch, noise=noise)
    policy.config.compile_sampling, policy.config.compile_backend = True, "aot_eager"
    compiled = policy.predict_action_chunk(batch, noise=noise)
    assert policy.model.sampling_velocity.compiled is not None  # the compiled path really ran
    torch.testing.assert_close(compiled, eager, atol=1e-5, rtol=1e-5)
    again = policy.predict_action_chunk(batch, noise=torch.randn_like(noise))  # reused, new input
    assert again.shape == eager.shape and (again - compiled).abs().max() > 1e-4


def test_pi05_compiled_sampling_equals_eager(tiny_pi05_policy, randomize_adarms, raw_batch) -> None:
    policy, pre, _ = tiny_pi05_policy(chunk_size=H, n_action_steps=H)
    randomize_adarms(policy)  # open the zero-init gates so the prefix cache matters
    policy.eval()
    batch = pre(raw_batch(batch_size=2, horizon=H))
    noise = torch.randn(2, H, layout.ACTION_DIM)
    eager = policy.predict_action_chunk(batch, noise=noise)
    policy.config.compile_sampling, policy.config.compile_backend = True, "aot_eager"
    compiled = policy.predict_action_chunk(batch, noise=noise)
    assert policy.model.denoise_step.compiled is not None
    torch.testing.assert_close(compiled, eager, atol=1e-5, rtol=1e-5)
    again = policy.predict_action_chunk(batch, noise=torch.randn_like(noise))
    assert (again - compiled).abs().max() > 1e-4
