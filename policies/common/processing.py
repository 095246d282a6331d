"""Pipeline plumbing shared by the policies' processor factories.

LeRobot's `batch_to_transition` keeps only observation.*, action, *_is_pad, task and index keys,
so the per-sample `source_id` (layout.SOURCE_ID_KEY) would be dropped before normalization.
Our pipelines use `batch_to_transition_with_source`, which keeps it in the complementary data
(and `transition_to_batch` puts complementary data back into the batch, so the policy sees it).
Load saved pipelines with `load_pre_post_processors` to get the same converters back.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import PolicyProcessorPipeline, ProcessorStep
from lerobot.processor.converters import (
    batch_to_transition,
    policy_action_to_transition,
    transition_to_batch,
    transition_to_policy_action,
)
from lerobot.processor import EnvTransition, TransitionKey
from lerobot.utils.constants import (
    OBS_LANGUAGE_ATTENTION_MASK,
    OBS_LANGUAGE_TOKENS,
    POLICY_POSTPROCESSOR_DEFAULT_NAME,
    POLICY_PREPROCESSOR_DEFAULT_NAME,
)
from torch import Tensor

from dexroam_train.core import layout
from dexroam_train.policies.common.normalization import (
    make_normalizer_steps,  # also registers the steps
)


def batch_to_transition_with_source(batch: dict[str, Any]) -> EnvTransition:
    transition = batch_to_transition(batch)
    if layout.SOURCE_ID_KEY in batch:
        comp = dict(transition.get(TransitionKey.COMPLEMENTARY_DATA) or {})
        comp[layout.SOURCE_ID_KEY] = batch[layout.SOURCE_ID_KEY]
        transition[TransitionKey.COMPLEMENTARY_DATA] = comp
    return transition


def normalizer_steps_for(
    config: Any, dataset_stats: dict[str, Any] | None
) -> tuple[ProcessorStep, ProcessorStep]:
    """The (normalize, unnormalize) steps of a policy config: its features, its
    `normalization_mapping` and `per_source_stats`, from the dataset stats."""
    config.validate_features()
    return make_normalizer_steps(
        {**config.input_features, **config.output_features},
        config.normalization_mapping,
        dataset_stats,
        per_source=config.per_source_stats,
    )


class PromptTokensStep(ProcessorStep):
    """Base of the policies' prompt steps: task text in, `observation.language.tokens` /
    `.attention_mask` out; features pass through unchanged (LeRobot's tokenizer step does the same)."""

    @staticmethod
    def task_texts(transition: EnvTransition, task_key: str, policy: str) -> list[str]:
        tasks = (transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}).get(task_key)
        if tasks is None:
            raise KeyError(f"{policy} preprocessor: the batch lacks the task text {task_key!r}")
        return [tasks] if isinstance(tasks, str) else list(tasks)

    @staticmethod
    def with_tokens(transition: EnvTransition, ids: Tensor, mask: Tensor) -> EnvTransition:
        transition = transition.copy()
        obs = dict(transition.get(TransitionKey.OBSERVATION) or {})
        obs[OBS_LANGUAGE_TOKENS] = ids
        obs[OBS_LANGUAGE_ATTENTION_MASK] = mask
        transition[TransitionKey.OBSERVATION] = obs
        return transition

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def make_pipelines(
    input_steps: list, output_steps: list
) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    """(preprocessor, postprocessor) with LeRobot's default names and our source-keeping input."""
    pre = PolicyProcessorPipeline[dict[str, Any], dict[str, Any]](
        steps=input_steps,
        name=POLICY_PREPROCESSOR_DEFAULT_NAME,
        to_transition=batch_to_transition_with_source,
        to_output=transition_to_batch,
    )
    post = PolicyProcessorPipeline(
        steps=output_steps,
        name=POLICY_POSTPROCESSOR_DEFAULT_NAME,
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post


def _register_policy_steps() -> None:
    """Import every registered policy's processor module so that its steps are in LeRobot's
    ProcessorStepRegistry before a saved pipeline names them."""
    import importlib

    from dexroam_train.policies import factory

    for policy_type in factory.known_policy_types():
        _, _, module, _ = factory._lookup(policy_type)
        importlib.import_module(module)


def load_pre_post_processors(
    pretrained_dir: str | Path, overrides: dict[str, Any] | None = None
) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    """Load the two pipelines saved next to a policy (`save_pretrained` layout)."""
    _register_policy_steps()
    pre = PolicyProcessorPipeline.from_pretrained(
        str(pretrained_dir),
        config_filename=f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json",
        overrides=overrides or {},
        to_transition=batch_to_transition_with_source,
        to_output=transition_to_batch,
    )
    post = PolicyProcessorPipeline.from_pretrained(
        str(pretrained_dir),
        config_filename=f"{POLICY_POSTPROCESSOR_DEFAULT_NAME}.json",
        to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action,
    )
    return pre, post
