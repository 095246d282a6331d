"""Policy step benchmark: train-step time and action-chunk latency per policy.

    python bench/policy_step.py --policy pi05            # tiny on CPU (+ real size bf16 if CUDA)
    python bench/policy_step.py --policy pi05 --real-on-cpu-smoke   # the CUDA code path, tiny, CPU
    python bench/policy_step.py --policy groot           # GR00T-style: tiny CPU (+ real N1.7 bf16 if CUDA)
    python bench/policy_step.py --policy pi05 --real-on-cpu   # real size, bf16, on CPU: FLOPs and op counts
    python bench/policy_step.py --smoke      # both policies, every CPU path (the counts on the tiny
                                             # model), in seconds: CI runs it so that it cannot rot

--real-on-cpu builds the REAL-size model on the CPU (pi05 needs ~14 GiB RAM, groot ~10 GiB) and
runs one action chunk at batch 1, split into its once-per-chunk part (vision + language prefix /
VL features) and one Euler step; it prints, for each part, the FLOPs (torch's FlopCounterMode),
the aten ops dispatched (those that launch a kernel on a GPU, views apart) and the CPU time, then
the per-chunk totals. From them it derives two lower bounds for one H100 (989 dense bf16 TFLOP/s,
3.35 TB/s HBM): the compute floor and the weight-read floor. They are arithmetic, not a
measurement; on a GPU at batch 1 the eager op count (host-side launch cost) dominates, which is
what `compile_sampling` (CUDA graphs of the repeated step) removes.

CPU: the tiny config (fp32): train step (forward + backward + AdamW) and inference latency per
chunk, with the baseline measured in the same run (pi05: sampling WITHOUT the prefix KV cache,
i.e. the full joint pass in each of the 10 Euler steps; the ratio is the cache's speed-up;
groot: the VLM re-run in each of the 4 Euler steps, against features computed once).
CUDA (when present): the real-size config in bf16: train steps/s and peak memory at the paper's
per-GPU batch, chunk latency at batch 1 (issue target on one H100: <= 100 ms with 10 steps).
Each policy adds a `bench_<name>` function to BENCHES.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from dexroam_train.core import layout

# --smoke: every CPU path of the benchmark (the tiny bf16 path and the FLOP / op counting of
# --real-on-cpu, on the tiny model) in seconds; its figures mean nothing there
SMOKE = {
    "repeats": 2,
    "cpu_batch": 1,
    "skip_cuda": True,
    "real_on_cpu_smoke": True,
    "real_train": True,
    "cpu_threads_real": 1,
    "gpu_batch": 1,
    "groot_gpu_batch": 1,
}


def _timeit(
    fn: Callable[[], object], repeats: int, warmup: int, device: torch.device
) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - t0)
    return times


def _fmt(times: list[float]) -> str:
    med = statistics.median(times)
    return f"median {med * 1e3:8.1f} ms  (min {min(times) * 1e3:.1f}, n={len(times)})"


def _reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)


def _peak_gib(device: torch.device) -> float:
    """Peak allocated GPU memory since the last reset (nan on CPU)."""
    return (
        torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else float("nan")
    )


def _base_batch(config, batch_size: int, device: torch.device, hw) -> tuple[dict, torch.Generator]:
    """Stereo views at the dataset's 640x480 (letterboxed inside the policy), state, normalized
    action chunk and its pad mask; the generator continues for the policy's prompt tokens."""
    g = torch.Generator().manual_seed(0)
    batch = {
        key: torch.rand(batch_size, 3, *hw, generator=g).to(device) for key in layout.IMAGE_KEYS
    }
    batch[layout.STATE_KEY] = torch.randn(batch_size, layout.STATE_DIM, generator=g).to(device)
    batch[layout.ACTION_KEY] = torch.randn(
        batch_size, config.chunk_size, layout.ACTION_DIM, generator=g
    ).to(device)
    batch["action_is_pad"] = torch.zeros(
        batch_size, config.chunk_size, dtype=torch.bool, device=device
    )
    return batch, g


def _time_train_steps(
    policy,
    params: list,
    batch: dict,
    device: torch.device,
    repeats: int,
    warmup: int,
    autocast_bf16: bool = False,
) -> tuple[list[float], float]:
    """fwd + bwd + AdamW on `params`: (step times, peak GiB); frees optimizer state and grads."""
    opt = torch.optim.AdamW(params, lr=1e-5, weight_decay=1e-10, foreach=device.type == "cuda")
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=autocast_bf16)

    def train_step() -> None:
        policy.train()
        with autocast:
            loss, _ = policy.forward(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    _reset_peak(device)
    times = _timeit(train_step, repeats, warmup, device)
    peak = _peak_gib(device)
    opt.state.clear()  # free the AdamW moments now (the closure keeps `opt` itself)
    for p in policy.parameters():
        p.grad = None
    if device.type == "cuda":
        torch.cuda.empty_cache()
    return times, peak


def _report_train(r: dict) -> None:
    print(
        f"train step (batch {r['train_batch']}, fwd+bwd+AdamW):  {_fmt(r['train'])}"
        f"  -> {1 / statistics.median(r['train']):.2f} steps/s"
    )
    if r["train_peak"] == r["train_peak"]:  # nan on CPU
        print(f"train peak memory: {r['train_peak']:.2f} GiB")


def _report_inference_tail(
    r: dict, eager: list[float], compiled_name: str, eager_name: str
) -> None:
    if r["infer_peak"] == r["infer_peak"]:
        print(f"inference peak memory: {r['infer_peak']:.2f} GiB")
    if r.get("compiled"):
        ratio = statistics.median(eager) / statistics.median(r["compiled"])
        print(
            f"chunk latency, {compiled_name}: {_fmt(r['compiled'])}  ({ratio:.2f}x vs {eager_name})"
        )


# ----------------------------------------------------------------------------------------- pi05
def _pi05_batch(config, batch_size: int, device: torch.device, hw=(480, 640)) -> dict:
    """A preprocessed batch: stereo views at the dataset's 640x480 (letterboxed inside the
    policy), random prompt tokens filling ~85% of tokenizer_max_length, normalized actions."""
    from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS

    batch, g = _base_batch(config, batch_size, device, hw)
    length = config.tokenizer_max_length
    batch[OBS_LANGUAGE_TOKENS] = torch.randint(
        0, config.vocab_size, (batch_size, length), generator=g
    ).to(device)
    mask = torch.zeros(batch_size, length, dtype=torch.bool)
    mask[:, : int(0.85 * length)] = True
    batch[OBS_LANGUAGE_ATTENTION_MASK] = mask.to(device)
    return batch


def _pi05_measure(
    config,
    device: torch.device,
    train_batch: int,
    repeats: int,
    warmup: int,
    image_hw=(480, 640),
    compile_sampling: bool = False,
) -> dict:
    from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

    torch.manual_seed(0)
    t0 = time.perf_counter()
    with torch.device(device):
        policy = DexroamPi05Policy(config)
    build_s = time.perf_counter() - t0
    n_params = sum(p.numel() for p in policy.parameters())
    batch = _pi05_batch(config, train_batch, device, image_hw)
    train_times, train_peak = _time_train_steps(
        policy, list(policy.parameters()), batch, device, repeats, warmup
    )

    policy.eval()
    one = _pi05_batch(config, 1, device, image_hw)
    inputs = policy._inputs(one)
    noise = torch.randn(1, config.chunk_size, layout.ACTION_DIM, device=device)

    def sample(cache: bool) -> Callable[[], object]:
        return lambda: policy.model.sample_actions(*inputs, noise=noise, use_kv_cache=cache)

    _reset_peak(device)
    cached = _timeit(sample(True), repeats, warmup, device)
    infer_peak = _peak_gib(device)
    uncached = _timeit(sample(False), max(3, repeats // 2), 1, device)
    full = _timeit(lambda: policy.predict_action_chunk(one, noise=noise), repeats, warmup, device)
    compiled = None
    if compile_sampling:  # torch.compile'd denoising step (CUDA graphs on GPU); compile time apart
        policy.config.compile_sampling = True
        t0 = time.perf_counter()
        sample(True)()
        compile_s = time.perf_counter() - t0
        compiled = _timeit(sample(True), repeats, warmup, device)
        print(f"(compiled the denoising step in {compile_s:.0f} s)")
    return dict(
        build_s=build_s,
        params=n_params,
        train=train_times,
        train_peak=train_peak,
        cached=cached,
        uncached=uncached,
        full=full,
        infer_peak=infer_peak,
        train_batch=train_batch,
        compiled=compiled,
    )


def _pi05_report(title: str, r: dict, config) -> None:
    steps = config.num_inference_steps
    print(f"\n== pi05 {title}: {r['params'] / 1e6:.2f}M params (built in {r['build_s']:.1f} s) ==")
    _report_train(r)
    print(f"chunk latency, KV cache, {steps} Euler steps (batch 1): {_fmt(r['cached'])}")
    print(f"chunk latency incl. letterbox/_inputs (predict_action_chunk): {_fmt(r['full'])}")
    print(f"baseline, no KV cache (joint pass per step):      {_fmt(r['uncached'])}")
    ratio = statistics.median(r["uncached"]) / statistics.median(r["cached"])
    print(f"KV-cache speed-up vs baseline: {ratio:.2f}x")
    _report_inference_tail(r, r["cached"], "KV cache + compiled step", "eager cached")


# ---------------------------------------------------------------------------------------- groot
def _groot_batch(config, batch_size: int, device: torch.device, hw=(480, 640)) -> dict:
    """A preprocessed batch: stereo views at 640x480 (resized inside the policy), the prompt
    [vision_start, image_pad x n, vision_end] per view + random text ids, normalized actions."""
    from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS

    batch, g = _base_batch(config, batch_size, device, hw)
    image_part = (
        [config.vision_start_token_id]
        + [config.image_token_id] * config.tokens_per_image
        + [config.vision_end_token_id]
    ) * len(layout.IMAGE_KEYS)
    max_text = 32  # N1.7 prompts are not truncated: chat markers + a short task
    text_len = int(0.85 * max_text)
    vocab = config.vlm_text_config["vocab_size"]
    low = 1000 if vocab > 2000 else 10
    # random text ids never hit the vision markers (a stray image token would not match the features)
    specials = [config.image_token_id, config.vision_start_token_id, config.vision_end_token_id]
    high = min([vocab - 1, *(i for i in specials if i > low)])
    text = torch.randint(low, high, (batch_size, text_len), generator=g)
    total = len(image_part) + max_text
    ids = torch.zeros(batch_size, total, dtype=torch.long)
    ids[:, : len(image_part)] = torch.tensor(image_part)
    ids[:, len(image_part) : len(image_part) + text_len] = text
    mask = torch.zeros(batch_size, total, dtype=torch.long)
    mask[:, : len(image_part) + text_len] = 1
    batch[OBS_LANGUAGE_TOKENS], batch[OBS_LANGUAGE_ATTENTION_MASK] = ids.to(device), mask.to(device)
    return batch


def _groot_measure(
    config,
    device: torch.device,
    train_batch: int,
    repeats: int,
    warmup: int,
    bf16: bool = False,
    compile_sampling: bool = False,
) -> dict:
    """Train step (frozen VLM, trainable head; bf16 autocast on GPU) and chunk latency at batch 1
    (VL features once, 4 Euler steps through the DiT). Baseline in the same run: the naive
    sampler that re-runs the VLM in every Euler step."""
    from dexroam_train.policies.common import flow_matching as fm
    from dexroam_train.policies.groot.modeling_groot import DexroamGrootPolicy

    torch.manual_seed(0)
    t0 = time.perf_counter()
    with torch.device(device):
        policy = DexroamGrootPolicy(config)
    build_s = time.perf_counter() - t0
    n_params = sum(p.numel() for p in policy.parameters())
    n_train = sum(p.numel() for p in policy.get_optim_params())
    batch = _groot_batch(config, train_batch, device)
    train_times, train_peak = _time_train_steps(
        policy, policy.get_optim_params(), batch, device, repeats, warmup, autocast_bf16=bf16
    )

    policy.eval()
    if bf16:
        policy.to(torch.bfloat16)
    one = _groot_batch(config, 1, device)
    noise = torch.randn(
        1,
        config.chunk_size,
        layout.ACTION_DIM,
        device=device,
        dtype=torch.bfloat16 if bf16 else torch.float32,
    )
    model = policy.model

    @torch.no_grad()
    def naive() -> torch.Tensor:  # baseline: VLM + adapter recomputed per Euler step
        emb = model.embodiment_ids(one, 1, device)

        def v(x, t):
            vl, m, im = model.encode_vl(one)
            return -model.velocity(x, t, model.encode_state(one, emb), vl, m, im, emb)

        # the model's padded (action_steps, max_action_dim) chunk, as sample() integrates it
        return fm.euler_integrate(v, model.padded_noise(noise), config.num_inference_steps)

    @torch.no_grad()
    def vl_only() -> object:
        return model.encode_vl(one)

    _reset_peak(device)
    chunk = _timeit(lambda: policy.predict_action_chunk(one, noise=noise), repeats, warmup, device)
    infer_peak = _peak_gib(device)
    backbone = _timeit(vl_only, repeats, warmup, device)
    baseline = _timeit(naive, max(3, repeats // 2), 1, device)
    compiled = None
    if compile_sampling:  # torch.compile'd DiT step (CUDA graphs on GPU); compile time apart
        policy.config.compile_sampling = True
        t0 = time.perf_counter()
        policy.predict_action_chunk(one, noise=noise)
        print(f"(compiled the DiT step in {time.perf_counter() - t0:.0f} s)")
        compiled = _timeit(
            lambda: policy.predict_action_chunk(one, noise=noise), repeats, warmup, device
        )
    return dict(
        build_s=build_s,
        params=n_params,
        trainable=n_train,
        train=train_times,
        train_peak=train_peak,
        chunk=chunk,
        backbone=backbone,
        baseline=baseline,
        infer_peak=infer_peak,
        train_batch=train_batch,
        compiled=compiled,
    )


def _groot_report(title: str, r: dict, config) -> None:
    print(
        f"\n== groot {title}: {r['params'] / 1e6:.2f}M params, {r['trainable'] / 1e6:.2f}M trainable "
        f"(built in {r['build_s']:.1f} s) =="
    )
    _report_train(r)
    print(
        f"chunk latency, {config.num_inference_steps} Euler steps (batch 1, incl. image resize): {_fmt(r['chunk'])}"
    )
    print(f"  of which VLM + adapter (once per chunk):            {_fmt(r['backbone'])}")
    print(f"baseline, VLM re-run in every Euler step:             {_fmt(r['baseline'])}")
    ratio = statistics.median(r["baseline"]) / statistics.median(r["chunk"])
    print(f"speed-up of computing VL features once vs baseline: {ratio:.2f}x")
    _report_inference_tail(r, r["chunk"], "compiled DiT step", "eager")


# ---------------------------------------------------------------------------------- the bench
@dataclass(frozen=True)
class PolicyBench:
    """What differs between the policies' benches: their configs, measurement, report and the
    GPU latency target; `bench_policy` is the one path that runs them."""

    tiny: Callable[[], Any]  # the CPU fp32 config
    smoke: Callable[[], Any]  # the real-size code path (bf16) at the tiny size, on CPU
    real: Callable[[argparse.Namespace], Any]  # the published size, CUDA bf16
    measure: Callable[..., dict]
    report: Callable[[str, dict, Any], None]
    gpu_batch: Callable[[argparse.Namespace], int]
    bf16_kwargs: dict  # what `measure` needs for the bf16 runs
    latency_key: str  # the measured chunk latency without compile
    latency_target_ms: float
    steps_label: str


def _pi05_bench() -> PolicyBench:
    from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config

    def real(args):
        config = DexroamPi05Config.real(
            dtype="bfloat16", device="cuda", gradient_checkpointing=args.grad_ckpt
        )
        config.tokenizer_path = "not-needed-for-bench"  # tokens are synthesized directly
        return config

    return PolicyBench(
        tiny=lambda: DexroamPi05Config.tiny(chunk_size=32, n_action_steps=32, device="cpu"),
        smoke=lambda: DexroamPi05Config.tiny(
            chunk_size=32, n_action_steps=32, dtype="bfloat16", device="cpu"
        ),
        real=real,
        measure=_pi05_measure,
        report=_pi05_report,
        gpu_batch=lambda args: args.gpu_batch,
        bf16_kwargs={"image_hw": (480, 640)},
        latency_key="cached",
        latency_target_ms=100.0,
        steps_label="10 steps",
    )


def _groot_bench() -> PolicyBench:
    from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig

    return PolicyBench(
        tiny=lambda: DexroamGrootConfig(preset="tiny", device="cpu"),
        smoke=lambda: DexroamGrootConfig(preset="tiny", device="cpu", vlm_dtype="bfloat16"),
        real=lambda args: DexroamGrootConfig(
            preset="n1d7", device="cuda", vlm_dtype="bfloat16", tokenizer_name="unused"
        ),
        measure=_groot_measure,
        report=_groot_report,
        gpu_batch=lambda args: args.groot_gpu_batch,
        bf16_kwargs={"bf16": True},
        latency_key="chunk",
        latency_target_ms=50.0,
        steps_label="4 steps",
    )


def bench_policy(bench: PolicyBench, args: argparse.Namespace) -> None:
    """Tiny on CPU (fp32), optionally the bf16 path at the tiny size on CPU, and the published
    size in bf16 on a GPU when there is one."""
    torch.set_num_threads(args.threads)
    cpu = torch.device("cpu")
    load = os.getloadavg()[0]
    print(
        f"CPU load average (1 min) at start: {load:.1f} on {os.cpu_count()} cores "
        "(times scale with the load)"
    )
    tiny = bench.tiny()
    r = bench.measure(tiny, cpu, train_batch=args.cpu_batch, repeats=args.repeats, warmup=2)
    bench.report(f"tiny, CPU fp32, {args.threads} thread(s)", r, tiny)
    if args.real_on_cpu_smoke:  # the CUDA code path (bf16), tiny, on CPU
        smoke = bench.smoke()
        bf16 = {k: v for k, v in bench.bf16_kwargs.items() if k != "image_hw"}
        r = bench.measure(smoke, cpu, train_batch=2, repeats=3, warmup=1, **bf16)
        bench.report("tiny, CPU bf16 (smoke of the real-size path)", r, smoke)
    if torch.cuda.is_available() and not args.skip_cuda:
        gpu = torch.device("cuda")
        real = bench.real(args)
        print(f"\nGPU: {torch.cuda.get_device_name(gpu)}")
        r = bench.measure(
            real,
            gpu,
            train_batch=bench.gpu_batch(args),
            repeats=args.repeats,
            warmup=3,
            compile_sampling=args.compile,
            **bench.bf16_kwargs,
        )
        bench.report("REAL size, CUDA bf16", r, real)
        lat = statistics.median(r["compiled"] or r[bench.latency_key]) * 1e3
        target = bench.latency_target_ms
        print(
            f"target: chunk latency <= {target:.0f} ms with {bench.steps_label} -> {lat:.1f} ms "
            f"({'met' if lat <= target else 'NOT met'})"
        )
    elif not torch.cuda.is_available():
        print("\n(no CUDA device here: real-size bf16 numbers need a GPU)")


# ------------------------------------------------------------------- real size on CPU: counts
H100_BF16_FLOPS = 989e12  # dense bf16 tensor-core peak (SXM datasheet)
H100_HBM_BYTES_PER_S = 3.35e12
# aten ops that only re-describe memory: no kernel launch on a GPU
_VIEW_OPS = {
    "view",
    "_unsafe_view",
    "t",
    "transpose",
    "unsqueeze",
    "squeeze",
    "slice",
    "select",
    "alias",
    "expand",
    "permute",
    "as_strided",
    "unbind",
    "split",
    "split_with_sizes",
    "chunk",
    "detach",
    "reshape",
    "unfold",
    "narrow",
    "lift_fresh",
    "_reshape_alias",
    "view_as_real",
    "view_as_complex",
}


class _OpCounter(TorchDispatchMode):
    """Counts the aten ops a call dispatches, split into views and kernel-launching ops."""

    def __init__(self) -> None:
        super().__init__()
        self.views = 0
        self.kernels = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.overloadpacket.__name__.removesuffix("_")
        if name in _VIEW_OPS:
            self.views += 1
        else:
            self.kernels += 1
        return func(*args, **(kwargs or {}))


def _count(fn: Callable[[], object]) -> dict:
    """FLOPs, kernel ops and CPU seconds of one call of `fn` (timed apart from the counting)."""
    with torch.no_grad():
        with FlopCounterMode(display=False) as flops, _OpCounter() as ops:
            fn()
        t0 = time.perf_counter()
        fn()
        seconds = time.perf_counter() - t0
    return dict(flops=flops.get_total_flops(), kernels=ops.kernels, views=ops.views, cpu_s=seconds)


def _count_train_step(policy, batch: dict, batch_size: int) -> None:
    """FLOPs of one training forward + backward (bf16 autocast, batch 1) and the H100 compute
    floor of a train step at `batch_size` (FLOPs scale linearly with the batch)."""
    policy.train()
    with FlopCounterMode(display=False) as flops:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss, _ = policy.forward(batch)
        loss.backward()
    t0 = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, _ = policy.forward(batch)
    loss.backward()
    seconds = time.perf_counter() - t0
    policy.zero_grad(set_to_none=True)
    policy.eval()
    per_sample = flops.get_total_flops()
    floor_ms = per_sample * batch_size / H100_BF16_FLOPS * 1e3
    print(
        f"  train fwd+bwd (batch 1): {per_sample / 1e12:.2f} TFLOP, CPU {seconds:.1f} s, finite loss "
        f"{bool(torch.isfinite(loss))}; at the paper's per-GPU batch {batch_size}: H100 compute floor "
        f"{floor_ms:.0f} ms/step of bf16 math at peak (arithmetic, not measured)"
    )


def _weight_bytes(modules: list[torch.nn.Module]) -> int:
    return sum(p.numel() * p.element_size() for m in modules for p in m.parameters())


def _report_counts(
    name: str, params: int, once: dict, step: dict, steps: int, once_bytes: int, step_bytes: int
) -> None:
    total = {k: once[k] + steps * step[k] for k in ("flops", "kernels", "views", "cpu_s")}
    print(
        f"\n== {name}, bf16, CPU ({torch.get_num_threads()} threads), batch 1: "
        f"{params / 1e6:.1f}M params =="
    )
    for title, r in (
        ("once per chunk", once),
        ("one Euler step", step),
        (f"chunk ({steps} steps)", total),
    ):
        print(
            f"{title:>22}: {r['flops'] / 1e12:7.3f} TFLOP  {r['kernels']:6d} kernel ops  "
            f"{r['views']:6d} view ops  CPU {r['cpu_s']:7.2f} s"
        )
    compute_ms = total["flops"] / H100_BF16_FLOPS * 1e3
    read_ms = (once_bytes + steps * step_bytes) / H100_HBM_BYTES_PER_S * 1e3
    print(
        f"H100 lower bounds per chunk (arithmetic, not measured): compute {compute_ms:.1f} ms, "
        f"weight reads {read_ms:.1f} ms; eager launches {total['kernels']} kernels, "
        f"with the step compiled to a CUDA graph {once['kernels']} + {steps} graph replays"
    )


def real_on_cpu_pi05(args: argparse.Namespace) -> None:
    from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config
    from dexroam_train.policies.pi05.modeling_pi05 import DexroamPi05Policy

    torch.set_num_threads(args.cpu_threads_real)
    preset = DexroamPi05Config.tiny if args.smoke else DexroamPi05Config.real
    cfg = preset(dtype="bfloat16", device="cpu")
    cfg.tokenizer_path = "not-needed-for-bench"  # tokens are synthesized directly
    torch.manual_seed(0)
    policy = DexroamPi05Policy(cfg).eval()
    model, cpu = policy.model, torch.device("cpu")
    inputs = policy._inputs(_pi05_batch(cfg, 1, cpu))
    x = torch.randn(1, cfg.chunk_size, layout.ACTION_DIM)
    t = torch.ones(1)
    state: dict = {}

    def once() -> None:
        prefix = model.embed_prefix(*inputs)
        state["kv"] = model.prefix_kv_cache(prefix)
        state["mask_pos"] = model.suffix_mask_and_positions(prefix[1], cfg.chunk_size)

    once_r = _count(once)
    step_r = _count(lambda: model.velocity_cached(state["kv"], *state["mask_pos"], x, t))
    out = policy.predict_action_chunk(_pi05_batch(cfg, 1, cpu))
    if out.shape != (1, cfg.chunk_size, layout.ACTION_DIM) or not torch.isfinite(out).all():
        raise RuntimeError(f"real-size pi05 chunk is {tuple(out.shape)} / not finite")
    pwe = model.paligemma_with_expert
    _report_counts(
        "pi05: " + ("the tiny model (smoke)" if args.smoke else "REAL size"),
        sum(p.numel() for p in policy.parameters()),
        once_r,
        step_r,
        cfg.num_inference_steps,
        _weight_bytes([pwe.vision_tower, pwe.multi_modal_projector, pwe.language_model]),
        _weight_bytes(
            [
                pwe.expert,
                model.action_in_proj,
                model.action_out_proj,
                model.time_mlp_in,
                model.time_mlp_out,
            ]
        ),
    )
    if args.real_train:
        _count_train_step(policy, _pi05_batch(cfg, 1, cpu), args.gpu_batch)


def real_on_cpu_groot(args: argparse.Namespace) -> None:
    from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig
    from dexroam_train.policies.groot.modeling_groot import DexroamGrootPolicy

    torch.set_num_threads(args.cpu_threads_real)
    cfg = DexroamGrootConfig(
        preset="tiny" if args.smoke else "n1d7",
        device="cpu",
        vlm_dtype="bfloat16",
        tokenizer_name="unused",
    )
    torch.manual_seed(0)
    policy = DexroamGrootPolicy(cfg).to(torch.bfloat16).eval()
    model, cpu = policy.model, torch.device("cpu")
    batch = _groot_batch(cfg, 1, cpu)
    emb = model.embodiment_ids(batch, 1, cpu)
    x = torch.randn(1, cfg.action_steps, cfg.max_action_dim, dtype=torch.bfloat16)  # padded slots
    t = torch.ones(1)
    state: dict = {}

    def once() -> None:
        state["vl"] = model.encode_vl(batch)
        state["state"] = model.encode_state(batch, emb)

    once_r = _count(once)
    step_r = _count(lambda: model.velocity(x, t, state["state"], *state["vl"], emb))
    out = policy.predict_action_chunk(batch, noise=x)
    if out.shape != (1, cfg.chunk_size, layout.ACTION_DIM) or not torch.isfinite(out).all():
        raise RuntimeError(f"real-size groot chunk is {tuple(out.shape)} / not finite")
    _report_counts(
        "groot: " + ("the tiny model (smoke)" if args.smoke else "REAL size (N1.7)"),
        sum(p.numel() for p in policy.parameters()),
        once_r,
        step_r,
        cfg.num_inference_steps,
        _weight_bytes([model.vlm, model.vl_norm, model.vl_adapter, model.state_encoder]),
        _weight_bytes([model.dit, model.action_encoder, model.action_decoder]),
    )
    if args.real_train:
        policy.float()  # as training runs it: the head in float32 under autocast, the frozen VLM bf16
        model.vlm.to(torch.bfloat16)
        _count_train_step(policy, _groot_batch(cfg, 1, cpu), args.groot_gpu_batch)


BENCHES: dict[str, Callable[[argparse.Namespace], None]] = {
    "pi05": lambda args: bench_policy(_pi05_bench(), args),
    "groot": lambda args: bench_policy(_groot_bench(), args),
}
REAL_ON_CPU: dict[str, Callable[[argparse.Namespace], None]] = {
    "pi05": real_on_cpu_pi05,
    "groot": real_on_cpu_groot,
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy", choices=sorted(BENCHES), help="required unless --smoke")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="CPU intra-op threads (1: steadier timings on a busy machine)",
    )
    parser.add_argument("--cpu-batch", type=int, default=4)
    parser.add_argument("--gpu-batch", type=int, default=2, help="paper: per-GPU batch 2 (pi0.5)")
    parser.add_argument(
        "--groot-gpu-batch", type=int, default=6, help="paper: per-GPU batch 6 (GR00T)"
    )
    parser.add_argument("--grad-ckpt", action="store_true", help="gradient checkpointing on GPU")
    parser.add_argument("--skip-cuda", action="store_true")
    parser.add_argument(
        "--compile",
        action="store_true",
        help="also time the torch.compile'd denoising / DiT step (GPU: CUDA graphs)",
    )
    parser.add_argument(
        "--real-on-cpu-smoke",
        action="store_true",
        help="also run the bf16 code path of the real-size bench with a tiny model on CPU",
    )
    parser.add_argument(
        "--real-on-cpu",
        action="store_true",
        help="instead: the REAL-size model in bf16 on CPU, FLOPs / op counts per chunk",
    )
    parser.add_argument(
        "--real-train",
        action="store_true",
        help="with --real-on-cpu: also count one real-size training fwd+bwd (pi05: ~20 GiB RAM)",
    )
    parser.add_argument(
        "--cpu-threads-real",
        type=int,
        default=os.cpu_count() or 1,
        help="CPU threads for --real-on-cpu (the math is large: use them all)",
    )
    parser.add_argument("--smoke", action="store_true", help=f"a seconds-long run: {SMOKE}")
    args = parser.parse_args()
    if not args.smoke:
        if args.policy is None:
            parser.error("--policy is required (or --smoke)")
        (REAL_ON_CPU if args.real_on_cpu else BENCHES)[args.policy](args)
        return
    vars(args).update(SMOKE)
    for name in [args.policy] if args.policy else sorted(BENCHES):
        BENCHES[name](args)
        REAL_ON_CPU[name](args)  # the counting path, on the tiny model


if __name__ == "__main__":
    main()
