"""Image inputs for the VLM backbones: letterbox both stereo views to the backbone resolution,
then normalize as the backbone expects ([-1, 1] for SigLIP / Qwen-VL, ImageNet mean/std for
others). Batch images arrive as LeRobot gives them: (B, 3, H, W) float in [0, 1].

`groot_n1d7_resize` is GR00T N1.7's evaluation image transform instead of the letterbox: the
frame is quantized to uint8, resized (not aspect-preserving) to the target square, centre-cropped
by image_crop_size / image_size and resized back, bicubic with antialiasing, as Isaac-GR00T and
LeRobot's `groot` feed Qwen3-VL.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from dexroam_train.core import layout

ImageNorm = Literal["minus_one_one", "imagenet", "none"]
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def letterbox(images: Tensor, height: int, width: int, pad_value: float = 0.0) -> Tensor:
    """Resize (..., C, H, W) keeping the aspect ratio so it fits (height, width), centred, padded
    with `pad_value` (in the input's [0, 1] range; 0 = black, as openpi's resize_with_pad)."""
    if images.ndim < 3:
        raise ValueError(f"letterbox expects (..., C, H, W), got {tuple(images.shape)}")
    lead = images.shape[:-3]
    x = images.reshape(-1, *images.shape[-3:])
    h, w = x.shape[-2:]
    if (h, w) == (height, width):
        return images
    ratio = min(height / h, width / w)
    new_h, new_w = max(1, round(h * ratio)), max(1, round(w * ratio))
    x = F.interpolate(
        x.float(), size=(new_h, new_w), mode="bilinear", align_corners=False, antialias=True
    )
    x = x.clamp(0.0, 1.0).to(images.dtype)
    top = (height - new_h) // 2
    left = (width - new_w) // 2
    x = F.pad(x, (left, width - new_w - left, top, height - new_h - top), value=pad_value)
    return x.reshape(*lead, *x.shape[-3:])


def to_uint8(images: Tensor) -> Tensor:
    """[0, 1] float -> uint8 by truncation (x * 255 cast), as LeRobot hands frames to GR00T;
    uint8 input passes through."""
    if images.dtype == torch.uint8:
        return images
    return (images.clamp(0, 1) * 255.0).to(torch.uint8)


def groot_n1d7_resize(images: Tensor, target: Sequence[int], crop: Sequence[int] | None) -> Tensor:
    """(N, 3, H, W) in [0, 1] or uint8 -> (N, 3, th, tw) uint8: resize to (th, th), centre crop of
    round(th * crop[0] / th) pixels (offset floored), resize to (th, tw)."""
    from torchvision.transforms import InterpolationMode
    from torchvision.transforms.v2 import functional as tvf

    th, tw = int(target[0]), int(target[1])
    x = tvf.resize(
        to_uint8(images), [th, th], interpolation=InterpolationMode.BICUBIC, antialias=True
    )
    if crop is not None:
        fraction = float(crop[0]) / th
        if 0.0 < fraction < 1.0:
            ch = max(1, round(x.shape[-2] * fraction))
            cw = max(1, round(x.shape[-1] * fraction))
            top, left = max(0, (x.shape[-2] - ch) // 2), max(0, (x.shape[-1] - cw) // 2)
            x = x[..., top : top + ch, left : left + cw]
    if tuple(x.shape[-2:]) != (th, tw):
        x = tvf.resize(x, [th, tw], interpolation=InterpolationMode.BICUBIC, antialias=True)
    return x


def normalize_image(images: Tensor, mode: ImageNorm) -> Tensor:
    """[0, 1] images -> the backbone's input range."""
    if mode == "minus_one_one":
        return images * 2.0 - 1.0
    if mode == "imagenet":
        mean = torch.tensor(IMAGENET_MEAN, device=images.device, dtype=images.dtype).view(3, 1, 1)
        std = torch.tensor(IMAGENET_STD, device=images.device, dtype=images.dtype).view(3, 1, 1)
        return (images - mean) / std
    if mode == "none":
        return images
    raise ValueError(f"unknown image normalization {mode!r}")


def batch_view(batch: Mapping[str, Tensor], key: str) -> Tensor:
    """One camera view of a batch as (B, 3, H, W): a 3-D single image gains a batch dim, a
    (B, T, C, H, W) history keeps its last step (n_obs_steps=1), channels-last frames (as LeRobot
    may hand them) are permuted. Raises naming the key if the view is absent or not RGB."""
    if key not in batch:
        raise KeyError(
            f"batch lacks image {key!r} (have {sorted(k for k in batch if 'image' in k)})"
        )
    img = batch[key]
    if img.ndim == 3:
        img = img.unsqueeze(0)
    if img.ndim == 5:
        img = img[:, -1]
    if img.ndim == 4 and img.shape[1] != 3 and img.shape[-1] == 3:
        img = img.permute(0, 3, 1, 2)
    if img.ndim != 4 or img.shape[1] != 3:
        raise ValueError(f"image {key!r} must be (B, 3, H, W), got {tuple(img.shape)}")
    return img


def prepare_views(
    batch: Mapping[str, Tensor],
    resolution: tuple[int, int],
    norm: ImageNorm,
    image_keys: Sequence[str] = layout.IMAGE_KEYS,
    *,
    transform: str = "letterbox",
    crop: Sequence[int] | None = None,
) -> Tensor:
    """Stack the stereo views into (B, V, 3, H, W), resized (`transform`: "letterbox", or
    "n1d7" = `groot_n1d7_resize` with `crop`) and normalized.

    Raises naming the missing key if a view is absent; a 3-D single image gains a batch dim."""
    views = []
    for key in image_keys:
        img = batch_view(batch, key)
        if transform == "n1d7":
            img = groot_n1d7_resize(img, resolution, crop).float() / 255.0
        else:
            img = letterbox(img, *resolution)
        views.append(normalize_image(img, norm))
    return torch.stack(views, dim=1)


def patchify_qwen_vl(
    images: Tensor, patch_size: int, temporal_patch_size: int, merge_size: int
) -> tuple[Tensor, Tensor]:
    """(N, C, H, W) normalized images -> Qwen2/3-VL vision input: flattened patches
    (N * grid_h * grid_w, C * T * p * p) and `image_grid_thw` (N, 3).

    Same patch order as transformers' Qwen2VLImageProcessor (merge-window major), so features
    match the published processor; H and W must be multiples of patch_size * merge_size."""
    n, c, h, w = images.shape
    unit = patch_size * merge_size
    if h % unit or w % unit:
        raise ValueError(f"image size {h}x{w} must be a multiple of patch*merge={unit}")
    x = images.unsqueeze(1).expand(n, temporal_patch_size, c, h, w)  # an image = T identical frames
    gh, gw = h // patch_size, w // patch_size
    x = x.reshape(
        n,
        1,
        temporal_patch_size,
        c,
        gh // merge_size,
        merge_size,
        patch_size,
        gw // merge_size,
        merge_size,
        patch_size,
    )
    x = x.permute(0, 1, 4, 7, 5, 8, 3, 2, 6, 9)
    flat = x.reshape(n * gh * gw, c * temporal_patch_size * patch_size * patch_size)
    grid = torch.tensor([[1, gh, gw]], dtype=torch.long, device=images.device).expand(n, 3)
    return flat, grid
