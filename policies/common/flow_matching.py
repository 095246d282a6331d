"""Flow-matching utilities shared by the policies.

Convention (openpi / GR00T share it up to the direction of t): x_t = t * noise + (1 - t) * action,
velocity target u = noise - action; t = 1 is pure noise, sampling integrates from t = 1 to 0 with
dx/dt = v. GR00T writes the same path with tau = 1 - t (x = tau * a + (1 - tau) * noise, target
a - noise, integrate tau 0 -> 1); `sample_time_groot` returns t in our convention.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor


def sample_time_pi05(
    batch_size: int, device: torch.device | str = "cpu", generator: torch.Generator | None = None
) -> Tensor:
    """openpi's t ~ Beta(1.5, 1) * 0.999 + 0.001 (more weight near t = 1, the noisy end)."""
    return _beta(1.5, 1.0, batch_size, device, generator) * 0.999 + 0.001


GROOT_TIME_FORMULAS = ("n1d7", "n1d5")


def sample_time_groot(
    batch_size: int,
    device: torch.device | str = "cpu",
    generator: torch.Generator | None = None,
    *,
    alpha: float = 1.5,
    beta: float = 1.0,
    s: float = 0.999,
    formula: str = "n1d7",
) -> Tensor:
    """Isaac-GR00T's action head `sample_time`, u ~ Beta(alpha, beta) (noise_beta_alpha=1.5,
    noise_beta_beta=1.0, noise_s=0.999), tau the data weight:
    N1.6/N1.7 tau = (1 - u) * s, in [0, s]; N1.5 tau = (s - u) / s, in [(s - 1) / s, 1].
    Returned as our t = 1 - tau so that `make_noisy_actions` and `velocity_target` are shared."""
    u = _beta(alpha, beta, batch_size, device, generator)
    if formula == "n1d7":
        tau = (1.0 - u) * s
    elif formula == "n1d5":
        tau = (s - u) / s
    else:
        raise ValueError(f"GR00T time formula {formula!r}: expected one of {GROOT_TIME_FORMULAS}")
    return 1.0 - tau


def sample_tau_groot(
    batch_size: int,
    device: torch.device | str = "cpu",
    *,
    alpha: float = 1.5,
    beta: float = 1.0,
    s: float = 0.999,
    formula: str = "n1d7",
) -> Tensor:
    """GR00T's data weight tau (GR00T's own time; t = 1 - tau in ours), drawn as Isaac-GR00T /
    LeRobot's `groot` draw it: u from torch.distributions.Beta on the CPU generator (float32),
    N1.7 tau = (1 - u) * s, N1.5 tau = (s - u) / s. One seed, the same tau as theirs."""
    dist = torch.distributions.Beta(
        torch.tensor(alpha, dtype=torch.float32),
        torch.tensor(beta, dtype=torch.float32),
        validate_args=False,
    )
    u = dist.sample((batch_size,)).to(device)
    if formula == "n1d7":
        return (1 - u) * s
    if formula == "n1d5":
        return (s - u) / s
    raise ValueError(f"GR00T time formula {formula!r}: expected one of {GROOT_TIME_FORMULAS}")


def _beta(a: float, b: float, n: int, device, generator) -> Tensor:
    """Beta(a, b) samples; Beta(a, 1) (both policies' case) exactly by inverse CDF u^(1/a), which
    honours `generator`; other b through torch.distributions (global RNG)."""
    if b == 1.0:
        u = torch.rand(n, generator=generator, device=generator.device if generator else "cpu")
        return u.clamp_min(1e-12).pow(1.0 / a).to(device)
    return torch.distributions.Beta(torch.tensor(a), torch.tensor(b)).sample((n,)).to(device)


def make_noisy_actions(actions: Tensor, noise: Tensor, t: Tensor) -> Tensor:
    """x_t = t * noise + (1 - t) * actions, with t of shape (B,)."""
    t = t.to(actions.dtype).view(-1, *([1] * (actions.ndim - 1)))
    return t * noise + (1.0 - t) * actions


def velocity_target(actions: Tensor, noise: Tensor) -> Tensor:
    return noise - actions


def euler_integrate(
    velocity_fn: Callable[[Tensor, Tensor], Tensor], noise: Tensor, num_steps: int
) -> Tensor:
    """Integrate from t = 1 (noise) to t = 0 in `num_steps` equal Euler steps.
    `velocity_fn(x_t, t)` gets t as a (B,) tensor and returns v with x's shape."""
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    dt = -1.0 / num_steps
    x = noise
    b = noise.shape[0]
    for i in range(num_steps):
        t = torch.full((b,), 1.0 + i * dt, device=noise.device, dtype=torch.float32)
        x = x + dt * velocity_fn(x, t).to(x.dtype)
    return x


def masked_mse(
    pred: Tensor, target: Tensor, action_is_pad: Tensor | None, dim_mask: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Mean squared error over valid (not padded) steps and dims.

    pred/target (B, H, D); action_is_pad (B, H) bool (True = padded, excluded); dim_mask (D,)
    optional bool of real action dims. Returns (scalar loss, per-element loss (B, H, D))."""
    err = (pred.float() - target.float()) ** 2
    weight = torch.ones_like(err)
    if action_is_pad is not None:
        weight = weight * (~action_is_pad.bool()).unsqueeze(-1).to(err.dtype)
    if dim_mask is not None:
        weight = weight * dim_mask.to(err.dtype).view(1, 1, -1)
    loss = (err * weight).sum() / weight.sum().clamp_min(1.0)
    return loss, err * weight
