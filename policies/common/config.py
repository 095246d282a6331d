"""LeRobot config hooks shared by the project's chunked flow-matching policies.

Both policies predict a `chunk_size`-step action chunk from one observation frame and train with
AdamW configured by `optimizer_*` fields; they differ only in values (their own dataclass
fields). `ChunkPolicyConfigMixin` supplies the hooks `PreTrainedConfig` asks for; put it before
`PreTrainedConfig` in the bases. `default_features` fills the project's batch contract (both
stereo views, 53-D state, 56-D action) where a dataset did not name features.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.optim.optimizers import AdamWConfig

from dexroam_train.core import layout
from dexroam_train.core.action_space import ActionSpace

logger = logging.getLogger(__name__)


@dataclass
class ChunkPolicyConfigMixin:
    """The fields both chunked flow-matching policies have, with the same meaning and default,
    and the `PreTrainedConfig` hooks built on them. A policy config lists it before
    `PreTrainedConfig` in its bases and declares only what is its own (including its
    `optimizer_lr`, `optimizer_betas`, `optimizer_weight_decay`: the values differ)."""

    # The action chunk: chunk_size actions are predicted, n_action_steps of them executed.
    chunk_size: int = 32
    n_action_steps: int = 32
    per_source_stats: bool = False  # one stats set per layout.SOURCES entry (needs source_id)
    # What the 56-D action slots mean (`dexroam_train.core.action_space`): set by the trainer
    # from the datasets' recorded mode and saved in config.json, where export, serving and
    # evaluation read it
    action_mode: str = "relative"
    # torch.compile of the repeated sampling step (CUDA graphs on a GPU); "aot_eager" checks the
    # compiled path on CPU in seconds
    compile_sampling: bool = False
    compile_mode: str | None = "reduce-overhead"
    compile_backend: str = "inductor"
    # Strict pretrained loading (policies/common/pretrained.py): the load fails, listing the
    # groups, when a checkpoint tensor is unused, a model tensor keeps its fresh init, or a
    # re-initialization is undeclared
    pretrained_strict: bool = True
    pretrained_reinit: list[str] | None = None
    pretrained_allow_unused: list[str] = field(default_factory=list)
    pretrained_allow_missing: list[str] = field(default_factory=list)
    optimizer_eps: float = 1e-8
    optimizer_grad_clip_norm: float = 1.0

    @property
    def action_space(self) -> ActionSpace:
        """The action space of the policy's actions (its typed `action_mode` field)."""
        return ActionSpace.parse(self.action_mode, where=f"{type(self).__name__}.action_mode")

    def adopt_recorded_action_mode(self, dataset_meta: Any) -> None:
        """Stock `lerobot-train` builds the policy with the dataset's `LeRobotDatasetMetadata`
        (our trainer sets `action_mode` itself): take the mode our converter recorded beside it
        (meta/dexroam.json), so that config.json saves the dataset's mode, not the default."""
        root = getattr(dataset_meta, "root", None)
        if root is None:
            return
        from dexroam_train.core.dataset_meta import DEXROAM_INFO, DexroamDatasetMetadata

        recorded = DexroamDatasetMetadata(root).action_mode
        if recorded is None or recorded == self.action_mode:
            return
        logger.warning(
            "%s.action_mode %r replaced by %r, recorded in %s",
            type(self).__name__,
            self.action_mode,
            recorded,
            f"{root}/{DEXROAM_INFO}",
        )
        self.action_mode = recorded

    @property
    def image_keys(self) -> tuple[str, ...]:
        """The camera features the policy reads (both stereo views by default)."""
        keys = tuple(
            k for k, ft in (self.input_features or {}).items() if ft.type is FeatureType.VISUAL
        )
        return keys or layout.IMAGE_KEYS

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    @property
    def observation_delta_indices(self) -> None:
        return None  # single-frame state and images (paper appendix)

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None


def default_features(
    input_features: dict[str, PolicyFeature], output_features: dict[str, PolicyFeature]
) -> None:
    """Add (in place) the stereo views, state and action of the project's layout where absent."""
    if not any(ft.type is FeatureType.VISUAL for ft in input_features.values()):
        for key in layout.IMAGE_KEYS:
            input_features[key] = PolicyFeature(
                FeatureType.VISUAL, (3, layout.IMAGE_HEIGHT, layout.IMAGE_WIDTH)
            )
    if layout.STATE_KEY not in input_features:
        input_features[layout.STATE_KEY] = PolicyFeature(FeatureType.STATE, (layout.STATE_DIM,))
    if layout.ACTION_KEY not in output_features:
        output_features[layout.ACTION_KEY] = PolicyFeature(FeatureType.ACTION, (layout.ACTION_DIM,))
