"""Pre/post-processors of the GR00T-style policy (LeRobot PolicyProcessorPipeline objects).

Preprocessor: rename (identity, for pretrained compatibility) -> add batch dim -> normalize state
and action (the project's one Normalizer; min-max, quantile or mean-std, pooled or per-source) ->
build the VLM prompt tokens -> device. Postprocessor: unnormalize the action chunk (robot stats)
-> cpu.

The prompt is GR00T N1.7's: the task text formalized (lower case, only letters, digits, spaces
and underscores kept), one chat-formatted user turn holding both views then the text, rendered
by the tokenizer's own chat template (Qwen3-VL's for a real tokenizer), each image placeholder
expanded to the view's token count as Qwen3-VL's processor does, left-padded to the longest
prompt of the batch. Images are resized and normalized inside the model
(policies/common/vision.py: N1.7's square resize + centre crop), so any camera size is served.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    EnvTransition,
    ProcessorStep,
    ProcessorStepRegistry,
    TransitionKey,
    RenameObservationsProcessorStep,
)

from dexroam_train.core import layout
from dexroam_train.policies.common.processing import (
    PromptTokensStep,
    make_pipelines,
    normalizer_steps_for,
)
from dexroam_train.policies.common.tokenizer import (
    BUILTIN_CHAT,
    IMAGE_PAD,
    QWEN_VL_CHAT_TEMPLATE,
    VISION_END,
    VISION_START,
    load_tokenizer,
)

from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig


def formalize_language(text: str) -> str:
    """GR00T N1.7's `formalize_language`: lower case, every character other than letters,
    digits, whitespace and '_' dropped (not replaced; spaces are kept as they are)."""
    return "".join(ch for ch in text.lower() if ch.isalnum() or ch.isspace() or ch == "_")


@ProcessorStepRegistry.register(name="dexroam_groot_prompt")
@dataclass
class GrootPromptTokenizerStep(PromptTokensStep):
    """Task text + image placeholders -> `observation.language.tokens` / `.attention_mask`
    (N1.7's chat-formatted prompt, left-padded to the batch's longest)."""

    tokenizer_name: str = BUILTIN_CHAT
    num_views: int = 2
    tokens_per_image: int = 4
    image_token_id: int = 5
    vision_start_token_id: int = 4
    vision_end_token_id: int = 6
    max_text_length: int | None = None  # unused (N1.7 does not truncate); older pipelines name it
    task_key: str = "task"
    formalize: bool = True

    def __post_init__(self) -> None:
        if not self.tokenizer_name:
            raise ValueError(
                "dexroam_groot: set policy.tokenizer_name to a local tokenizer directory"
            )
        self.tokenizer = load_tokenizer(self.tokenizer_name)
        for token, expected in (
            (IMAGE_PAD, self.image_token_id),
            (VISION_START, self.vision_start_token_id),
            (VISION_END, self.vision_end_token_id),
        ):
            found = self.tokenizer.convert_tokens_to_ids(token)
            if found is not None and found != self.tokenizer.unk_token_id and found != expected:
                raise ValueError(
                    f"tokenizer {self.tokenizer_name!r} has {token} = {found}, but the policy "
                    f"config says {expected}: tokenizer and VLM config do not match"
                )
        if self.tokenizer.pad_token_id is None:
            self.tokenizer.pad_token = self.tokenizer.eos_token
        self.tokenizer.padding_side = "left"  # as LeRobot's N1.7 processor
        self.chat_template = self.tokenizer.chat_template or QWEN_VL_CHAT_TEMPLATE

    def get_config(self) -> dict[str, Any]:
        return {
            k: getattr(self, k)
            for k in (
                "tokenizer_name",
                "num_views",
                "tokens_per_image",
                "image_token_id",
                "vision_start_token_id",
                "vision_end_token_id",
                "max_text_length",
                "task_key",
                "formalize",
            )
        }

    def prompt(self, task: str) -> str:
        """The chat-formatted prompt of one sample, image placeholders expanded. An empty task
        (or one formalizing to nothing) stays empty, as in the N1.7 release's processor, which
        puts the text as it is after the images (docs/policy_groot.md: not LeRobot 0.7's
        "perform the task")."""
        task = task or ""  # None from a batch without text: empty as well
        text = formalize_language(task) if self.formalize else task
        conversation = [
            {
                "role": "user",
                "content": [
                    *[{"type": "image"} for _ in range(self.num_views)],
                    {"type": "text", "text": text},
                ],
            }
        ]
        rendered = self.tokenizer.apply_chat_template(
            conversation,
            chat_template=self.chat_template,
            tokenize=False,
            add_generation_prompt=False,
        )
        if rendered.count(IMAGE_PAD) != self.num_views:
            raise ValueError(
                f"tokenizer {self.tokenizer_name!r}: its chat template rendered "
                f"{rendered.count(IMAGE_PAD)} image placeholders for {self.num_views} views"
            )
        return rendered.replace(IMAGE_PAD, IMAGE_PAD * self.tokens_per_image)

    def encode(self, tasks: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.tokenizer([self.prompt(t) for t in tasks], padding=True, return_tensors="pt")
        return out["input_ids"].long(), out["attention_mask"].long()

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        ids, mask = self.encode(self.task_texts(transition, self.task_key, "dexroam_groot"))
        return self.with_tokens(transition, ids, mask)


@ProcessorStepRegistry.register(name="dexroam_groot_clip_normalized")
@dataclass
class ClipNormalizedStep(ProcessorStep):
    """GR00T N1.7's `clip_outliers`: normalized state and action clamped to [-bound, bound]
    (min-max and quantile normalization map the stats' range onto [-1, 1]; values beyond it, e.g.
    past the q01/q99 quantiles, are clipped as the release's processor clips them). In the
    postprocessor it clamps the predicted action before unnormalizing (the release's decode)."""

    bound: float = 1.0
    state_key: str | None = layout.STATE_KEY
    clip_action: bool = True

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        transition = transition.copy()
        obs = transition.get(TransitionKey.OBSERVATION)
        if (
            self.state_key
            and isinstance(obs, dict)
            and isinstance(obs.get(self.state_key), torch.Tensor)
        ):
            obs = dict(obs)
            obs[self.state_key] = obs[self.state_key].clamp(-self.bound, self.bound)
            transition[TransitionKey.OBSERVATION] = obs
        action = transition.get(TransitionKey.ACTION)
        if self.clip_action and isinstance(action, torch.Tensor):
            transition[TransitionKey.ACTION] = action.clamp(-self.bound, self.bound)
        return transition

    def get_config(self) -> dict[str, Any]:
        return {"bound": self.bound, "state_key": self.state_key, "clip_action": self.clip_action}

    def transform_features(self, features):
        return features


_CLIPPED_MODES = ("MIN_MAX", "QUANTILES", "QUANTILE10")


def _clip_steps(config: DexroamGrootConfig) -> tuple[list, list]:
    """([input clip step], [output clip step]) where clip_normalized is on and a range-mapping
    normalization is used for state / action."""
    if not config.clip_normalized:
        return [], []
    mode = {k: str(getattr(v, "value", v)) for k, v in config.normalization_mapping.items()}
    clip_state = mode.get("STATE") in _CLIPPED_MODES
    clip_action = mode.get("ACTION") in _CLIPPED_MODES
    if not (clip_state or clip_action):
        return [], []
    pre = ClipNormalizedStep(
        state_key=layout.STATE_KEY if clip_state else None, clip_action=clip_action
    )
    post = [ClipNormalizedStep(state_key=None)] if clip_action else []
    return [pre], post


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
    )
    clip_in, clip_out = _clip_steps(config)
    input_steps = [
        RenameObservationsProcessorStep(rename_map={}),
        AddBatchDimensionProcessorStep(),
        normalize,
        *clip_in,
        prompt,
        DeviceProcessorStep(device=config.device or "cpu"),
    ]
    output_steps = [*clip_out, unnormalize, DeviceProcessorStep(device="cpu")]
    return make_pipelines(input_steps, output_steps)
