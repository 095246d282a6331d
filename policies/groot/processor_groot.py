"""Pre/post-processors of the GR00T-style policy (LeRobot PolicyProcessorPipeline objects).

Preprocessor: rename (identity, for pretrained compatibility) -> add batch dim -> normalize state
and action (the project's one Normalizer; min-max or mean-std, pooled or per-source) -> build
the VLM prompt tokens ([vision_start, image_pad x n, vision_end] per stereo view, then the task
text) -> device. Postprocessor: unnormalize the action chunk (robot stats) -> cpu.
Images are letterboxed and normalized inside the model (policies/common/vision.py), so the same
checkpoint serves any camera resolution.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import torch
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    ProcessorStepRegistry,
    RenameObservationsProcessorStep,
)
from lerobot.processor import EnvTransition

from dexroam_train.policies.common.processing import (
    PromptTokensStep,
    make_pipelines,
    normalizer_steps_for,
)
from dexroam_train.policies.common.tokenizer import (
    IMAGE_PAD,
    VISION_END,
    VISION_START,
    load_tokenizer,
)
from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig


def formalize_language(text: str) -> str:
    """Lower-case, no punctuation, single spaces (GR00T's `formalize_language`)."""
    text = re.sub(r"[^\w\s]", " ", text.lower())
    return " ".join(text.split())


@ProcessorStepRegistry.register(name="dexroam_groot_prompt")
@dataclass
class GrootPromptTokenizerStep(PromptTokensStep):
    """Task text + image placeholders -> `observation.language.tokens` / `.attention_mask`."""

    tokenizer_name: str = "builtin:tiny"
    num_views: int = 2
    tokens_per_image: int = 4
    image_token_id: int = 5
    vision_start_token_id: int = 4
    vision_end_token_id: int = 6
    max_text_length: int = 24
    task_key: str = "task"

    def __post_init__(self) -> None:
        if not self.tokenizer_name:
            raise ValueError("dexroam_groot: set policy.tokenizer_name to a local tokenizer directory")
        self.tokenizer = load_tokenizer(self.tokenizer_name)
        for token, expected in ((IMAGE_PAD, self.image_token_id), (VISION_START, self.vision_start_token_id),
                                (VISION_END, self.vision_end_token_id)):
            found = self.tokenizer.convert_tokens_to_ids(token)
            if found is not None and found != self.tokenizer.unk_token_id and found != expected:
                raise ValueError(f"tokenizer {self.tokenizer_name!r} has {token} = {found}, but the policy "
                                 f"config says {expected}: tokenizer and VLM config do not match")
        pad = self.tokenizer.pad_token_id
        self.pad_id = pad if pad is not None else (self.tokenizer.eos_token_id or 0)

    def get_config(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in (
            "tokenizer_name", "num_views", "tokens_per_image", "image_token_id", "vision_start_token_id",
            "vision_end_token_id", "max_text_length", "task_key")}

    def encode(self, tasks: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        image_part = ([self.vision_start_token_id] + [self.image_token_id] * self.tokens_per_image
                      + [self.vision_end_token_id]) * self.num_views
        total = len(image_part) + self.max_text_length
        ids = torch.full((len(tasks), total), self.pad_id, dtype=torch.long)
        mask = torch.zeros((len(tasks), total), dtype=torch.long)
        for i, task in enumerate(tasks):
            text = self.tokenizer(formalize_language(task), add_special_tokens=False)["input_ids"]
            seq = image_part + text[: self.max_text_length]
            ids[i, : len(seq)] = torch.tensor(seq)
            mask[i, : len(seq)] = 1
        return ids, mask

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        ids, mask = self.encode(self.task_texts(transition, self.task_key, "dexroam_groot"))
        return self.with_tokens(transition, ids, mask)


def make_dexroam_groot_pre_post_processors(
    config: DexroamGrootConfig, dataset_stats: dict[str, Any] | None = None
) -> tuple[Any, Any]:
    normalize, unnormalize = normalizer_steps_for(config, dataset_stats)
    prompt = GrootPromptTokenizerStep(
        tokenizer_name=config.tokenizer_name,
        num_views=len(config.image_keys),
        tokens_per_image=config.tokens_per_image,
        image_token_id=config.image_token_id,
        vision_start_token_id=config.vision_start_token_id,
        vision_end_token_id=config.vision_end_token_id,
        max_text_length=config.tokenizer_max_length,
    )
    input_steps = [
        RenameObservationsProcessorStep(rename_map={}),
        AddBatchDimensionProcessorStep(),
        normalize,
        prompt,
        DeviceProcessorStep(device=config.device or "cpu"),
    ]
    output_steps = [unnormalize, DeviceProcessorStep(device="cpu")]
    return make_pipelines(input_steps, output_steps)
