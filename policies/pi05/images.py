"""Image inputs of the pi0.5-style policy, as openpi / LeRobot's pi05 prepare them.

Each camera view (B, 3, H, W) in [0, 1] is resized keeping its aspect ratio to fit the square
SigLIP input (openpi `resize_with_pad_torch`: scale by the larger side ratio, sizes truncated
to integers, bilinear without antialiasing, centred black padding), then scaled to [-1, 1].
`empty_cameras` slots are appended as black images (-1 after scaling) whose mask is False, as
pi0.5 was pretrained with three image slots and LeRobot's `empty_cameras` fills the missing ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from dexroam_train.policies.common.vision import batch_view


def resize_with_pad(images: Tensor, height: int, width: int) -> Tensor:
    """(B, C, h, w) float in [0, 1] -> (B, C, height, width), aspect kept, centred black bars."""
    _, _, h, w = images.shape
    if (h, w) == (height, width):
        return images
    ratio = max(w / width, h / height)
    new_h, new_w = int(h / ratio), int(w / ratio)
    resized = F.interpolate(images, size=(new_h, new_w), mode="bilinear", align_corners=False)
    resized = resized.clamp(0.0, 1.0)
    top, extra_h = divmod(height - new_h, 2)
    left, extra_w = divmod(width - new_w, 2)
    return F.pad(resized, (left, left + extra_w, top, top + extra_h), mode="constant", value=0.0)


def prepare_images(
    batch: Mapping[str, Tensor],
    image_keys: Sequence[str],
    size: int,
    empty_cameras: int,
    device: torch.device,
) -> tuple[Tensor, Tensor]:
    """The views named by `image_keys`, then `empty_cameras` masked black slots:
    images (B, V, 3, size, size) in [-1, 1] float32 and their masks (B, V) bool."""
    views = []
    for key in image_keys:
        img = batch_view(batch, key)
        img = img.to(device=device, dtype=torch.float32)
        views.append(resize_with_pad(img, size, size) * 2.0 - 1.0)
    b = views[0].shape[0]
    masks = [torch.ones(b, dtype=torch.bool, device=device)] * len(views)
    for _ in range(empty_cameras):
        views.append(torch.full_like(views[0], -1.0))
        masks.append(torch.zeros(b, dtype=torch.bool, device=device))
    return torch.stack(views, dim=1), torch.stack(masks, dim=1)
