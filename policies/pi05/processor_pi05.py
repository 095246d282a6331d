"""Pre/post-processor pipelines of the pi0.5-style policy (LeRobot PolicyProcessorPipeline).

Preprocessor: add batch dim -> quantile-normalize state and action (common normalization,
pooled or per-source stats) -> discretize the normalized state into 256 bins over [-1, 1] and
write it into the prompt "Task: <task>, State: <b0 b1 ...>;\\nAction: " (openpi
`PaligemmaTokenizer.tokenize` for pi0.5) -> tokenize (BOS first, right padding to
`tokenizer_max_length`) -> device. Postprocessor: unnormalize the action -> CPU.

Building the pipelines refuses a `tokenizer_max_length` that the prompt of the state alone can
exceed, counted with the configured tokenizer itself (`Pi05StatePromptTokenizerStep.state_tokens`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import torch
from lerobot.processor import (
    RenameObservationsProcessorStep,
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    EnvTransition,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    TransitionKey,
)
from torch import Tensor

from dexroam_train.core import layout
from dexroam_train.policies.common.processing import (
    PromptTokensStep,
    make_pipelines,
    normalizer_steps_for,
)
from dexroam_train.policies.common.tokenizer import load_tokenizer
from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config

logger = logging.getLogger(__name__)


def discretize_state(state: Tensor, bins: int = 256) -> Tensor:
    """Normalized state in [-1, 1] -> bin index (np.digitize on linspace(-1, 1, bins + 1)[:-1],
    minus one, exactly as openpi and LeRobot's pi05: above 1 is the last bin, below -1 is -1)."""
    edges = torch.linspace(-1.0, 1.0, bins + 1, dtype=torch.float64)[:-1]
    return torch.bucketize(state.detach().double().cpu(), edges, right=True) - 1


def make_prompt(task: str, state_bins: Tensor) -> str:
    cleaned = task.strip().replace("_", " ").replace("\n", " ")
    state_str = " ".join(str(int(v)) for v in state_bins.tolist())
    return f"Task: {cleaned}, State: {state_str};\nAction: "


@ProcessorStepRegistry.register(name="dexroam_pi05_state_prompt_tokenizer")
@dataclass
class Pi05StatePromptTokenizerStep(PromptTokensStep):
    """Normalized state + task -> pi0.5 prompt -> `observation.language.{tokens,attention_mask}`."""

    tokenizer_path: str = "builtin:tiny"
    max_length: int = 200
    state_bins: int = 256
    task_key: str = "task"
    _tokenizer: Any = field(default=None, init=False, repr=False)

    @property
    def tokenizer(self):
        if self._tokenizer is None:
            self._tokenizer = load_tokenizer(self.tokenizer_path)
        return self._tokenizer

    def encode(self, prompt: str) -> list[int]:
        """Token ids of one prompt, BOS first (added when the tokenizer does not add it)."""
        bos = self.tokenizer.bos_token_id
        row = self.tokenizer(prompt, add_special_tokens=True)["input_ids"]
        if bos is not None and (not row or row[0] != bos):
            row = [bos, *row]
        return row

    def state_tokens(self, state_dim: int) -> int:
        """Tokens (BOS included) of the longest prompt a `state_dim`-D state gives with an empty
        task: what the state alone takes of `max_length`. Each dimension is written as its own
        whitespace-separated bin number (-1 .. state_bins - 1), which tokenizers that split at
        whitespace (the byte-level BPE of builtin:tiny, PaliGemma's SentencePiece) encode
        independently, so the longest prompt puts every dimension in the bin whose number takes
        the most tokens; every bin is tried."""
        return max(
            len(self.encode(make_prompt("", torch.full((state_dim,), b))))
            for b in range(-1, self.state_bins)
        )

    def check_state_fits(self, state_dim: int) -> int:
        """Refuse a `max_length` the state alone can exceed (pi0.5 sees the state only through
        the prompt, and truncation cuts its end); returns the tokens left for the task."""
        needed = self.state_tokens(state_dim)
        if needed > self.max_length:
            raise ValueError(
                f"DexroamPi05Config.tokenizer_max_length={self.max_length} cannot hold the pi0.5 "
                f"prompt of a {state_dim}-D state: with tokenizer {self.tokenizer_path!r} the "
                f"state alone takes up to {needed} tokens ('Task: , State: <{state_dim} bins>;"
                f"\\nAction: ' and BOS), before any task text; set tokenizer_max_length >= "
                f"{needed} plus room for the task"
            )
        return self.max_length - needed

    def tokenize(self, prompts: list[str]) -> tuple[Tensor, Tensor]:
        tok = self.tokenizer
        pad = tok.pad_token_id if tok.pad_token_id is not None else 0
        ids = torch.full((len(prompts), self.max_length), pad, dtype=torch.long)
        mask = torch.zeros((len(prompts), self.max_length), dtype=torch.bool)
        for i, prompt in enumerate(prompts):
            row = self.encode(prompt)
            if len(row) > self.max_length:
                logger.warning(
                    "pi05 prompt of %d tokens truncated to tokenizer_max_length=%d",
                    len(row),
                    self.max_length,
                )
                row = row[: self.max_length]
            ids[i, : len(row)] = torch.tensor(row, dtype=torch.long)
            mask[i, : len(row)] = True
        return ids, mask

    def __call__(self, transition: EnvTransition) -> EnvTransition:
        obs = transition.get(TransitionKey.OBSERVATION) or {}
        state = obs.get(layout.STATE_KEY)
        if state is None:
            raise KeyError(
                f"pi05 preprocessor: observation lacks {layout.STATE_KEY!r} (have {sorted(obs)})"
            )
        tasks = self.task_texts(transition, self.task_key, "pi05")
        # (B, D); a (B, T, D) history contributes its current frame, as LeRobot's pi05
        state2d = state[:, -1] if state.ndim == 3 else (state if state.ndim == 2 else state[None])
        if len(tasks) != state2d.shape[0]:
            raise ValueError(
                f"pi05 preprocessor: {len(tasks)} tasks for a batch of {state2d.shape[0]} states"
            )
        bins = discretize_state(state2d, self.state_bins)
        ids, mask = self.tokenize([make_prompt(task, bins[i]) for i, task in enumerate(tasks)])
        return self.with_tokens(transition, ids.to(state.device), mask.to(state.device))

    def get_config(self) -> dict[str, Any]:
        return {
            "tokenizer_path": self.tokenizer_path,
            "max_length": self.max_length,
            "state_bins": self.state_bins,
            "task_key": self.task_key,
        }


def state_dim_of(config: DexroamPi05Config) -> int:
    """The state width the prompt carries: the config's state feature, else the layout's."""
    feature = (config.input_features or {}).get(layout.STATE_KEY)
    return int(feature.shape[-1]) if feature is not None else layout.STATE_DIM


def make_dexroam_pi05_pre_post_processors(
    config: DexroamPi05Config,
    dataset_stats: dict[str, Any] | None = None,
) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    """(preprocessor, postprocessor) for `DexroamPi05Policy` from dataset stats (saved with it)."""
    if config.tokenizer_path is None:
        raise ValueError(
            "DexroamPi05Config.tokenizer_path is unset: give a local PaliGemma tokenizer directory "
            "(real size) or 'builtin:tiny' (tiny configs)"
        )
    normalize, unnormalize = normalizer_steps_for(config, dataset_stats)
    prompt = Pi05StatePromptTokenizerStep(
        tokenizer_path=config.tokenizer_path,
        max_length=config.tokenizer_max_length,
        state_bins=config.state_bins,
    )
    room = prompt.check_state_fits(state_dim_of(config))
    logger.info("pi05 prompt: %d of tokenizer_max_length tokens left for the task", room)
    input_steps: list[ProcessorStep] = [
        # a no-op here; stock lerobot-eval configures its rename map by this step's registry
        # name (`rename_observations_processor`), as GR00T's pipeline has it
        RenameObservationsProcessorStep(rename_map={}),
        AddBatchDimensionProcessorStep(),
        # normalization first: the state tokens discretize the *normalized* state
        normalize,
        prompt,
        DeviceProcessorStep(device=config.device or "cpu"),
    ]
    output_steps: list[ProcessorStep] = [unnormalize, DeviceProcessorStep(device="cpu")]
    return make_pipelines(input_steps, output_steps)
