"""pi0.5 prompt length: the state reaches the policy only through the prompt ("Task: <task>,
State: <53 bins>;\\nAction: "), so the tiny preset's tokenizer_max_length holds the longest
53-D state plus a 20-word task untruncated, and building the processors refuses a length the
state alone can exceed, counted with the configured tokenizer (tiny and real presets)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import torch

from dexroam_train.core import layout
from dexroam_train.policies.pi05.configuration_pi05 import DexroamPi05Config
from dexroam_train.policies.pi05.processor_pi05 import (
    discretize_state,
    make_dexroam_pi05_pre_post_processors,
    make_prompt,
)

TASK_20_WORDS = (
    "pick up the red cup from the kitchen table and place it carefully on the tray next to the sink"
)


def _prompt_step(pre):
    return pre.steps[3]  # after the rename, batch and normalizer steps


def test_tiny_prompt_holds_the_longest_state_and_a_20_word_task(
    policy_stats, raw_batch, caplog
) -> None:
    from importlib.resources import files

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    assert len(TASK_20_WORDS.split()) == 20
    node = OmegaConf.load(str(files("dexroam_train.conf") / "policy" / "pi05_tiny.yaml"))
    yaml_cfg = instantiate(node, _convert_="all", device="cpu")
    cfg = DexroamPi05Config.tiny(device="cpu")
    assert yaml_cfg.tokenizer_max_length == cfg.tokenizer_max_length  # one value, both places
    st = policy_stats()
    pre, _ = make_dexroam_pi05_pre_post_processors(cfg, dataset_stats=st)
    step = _prompt_step(pre)
    assert step.max_length == 256
    raw = raw_batch(batch_size=2, horizon=4)
    q01 = torch.as_tensor(st[layout.STATE_KEY]["q01"])
    q99 = torch.as_tensor(st[layout.STATE_KEY]["q99"])
    raw[layout.STATE_KEY][0] = q01 - 0.5 * (q99 - q01)  # every dimension in bin -1: the longest
    raw["task"] = [TASK_20_WORDS, TASK_20_WORDS]
    with caplog.at_level(logging.WARNING):
        out = pre(raw)
    assert "truncated" not in caplog.text
    ids, mask = out["observation.language.tokens"], out["observation.language.attention_mask"]
    assert int(mask.sum(dim=1).max()) < cfg.tokenizer_max_length
    text = step.tokenizer.decode(ids[0][mask[0]][1:])
    assert text == make_prompt(TASK_20_WORDS, torch.full((layout.STATE_DIM,), -1))


def test_state_tokens_is_the_longest_state_prompt(tiny_pi05_config, policy_stats) -> None:
    pre, _ = make_dexroam_pi05_pre_post_processors(tiny_pi05_config(), dataset_stats=policy_stats())
    step = _prompt_step(pre)
    worst = step.state_tokens(layout.STATE_DIM)
    g = torch.Generator().manual_seed(0)
    lengths = [
        len(step.encode(make_prompt("", discretize_state(2.4 * torch.rand(53, generator=g) - 1.2))))
        for _ in range(300)
    ]
    assert max(lengths) <= worst  # no state prompt is longer than the counted worst case
    assert len(step.encode(make_prompt("", torch.full((53,), -1)))) == worst  # and one reaches it


def test_a_length_the_state_alone_exceeds_is_refused_when_building(
    tiny_pi05_config, policy_stats
) -> None:
    # 128 was the tiny preset's length: the state could take more, cut from the prompt's end
    with pytest.raises(ValueError, match="tokenizer_max_length=128 cannot hold") as err:
        make_dexroam_pi05_pre_post_processors(
            tiny_pi05_config(tokenizer_max_length=128), dataset_stats=policy_stats()
        )
    assert "53-D state" in str(err.value) and "builtin:tiny" in str(err.value)


@pytest.fixture(scope="module")
def digit_splitting_tokenizer(tmp_path_factory) -> Path:
    """A stand-in for PaliGemma's tokenizer (Gemma's SentencePiece, not available offline) with
    the property that sizes the state: digits are split one by one and the space before a number
    is a piece of its own (" 255" -> "▁", "2", "5", "5"); BOS added as PaliGemma's does."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from tokenizers.processors import TemplateProcessing
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.Metaspace(), pre_tokenizers.Digits(individual_digits=True)]
    )
    tok.decoder = decoders.Metaspace()
    corpus = [make_prompt(TASK_20_WORDS, torch.arange(-1, 256)), "open the drawer, wipe the table"]
    trainer = trainers.BpeTrainer(
        vocab_size=300, special_tokens=["<pad>", "<bos>", "<eos>", "<unk>"]
    )
    tok.train_from_iterator(corpus * 20, trainer)
    tok.post_processor = TemplateProcessing(
        single="<bos> $A", special_tokens=[("<bos>", tok.token_to_id("<bos>"))]
    )
    path = tmp_path_factory.mktemp("digit_tokenizer")
    PreTrainedTokenizerFast(
        tokenizer_object=tok, bos_token="<bos>", eos_token="<eos>", pad_token="<pad>"
    ).save_pretrained(path)
    return path


def test_real_preset_is_checked_the_same_way(digit_splitting_tokenizer, policy_stats) -> None:
    real = DexroamPi05Config.real(device="cpu", tokenizer_path=str(digit_splitting_tokenizer))
    pre, _ = make_dexroam_pi05_pre_post_processors(real, dataset_stats=policy_stats())
    step = _prompt_step(pre)
    worst = step.state_tokens(layout.STATE_DIM)
    # 4 tokens per bin at most ("▁" + 3 digits) and the prompt's frame
    assert 53 * 4 < worst < real.tokenizer_max_length
    with pytest.raises(ValueError, match="tokenizer_max_length=200 cannot hold"):  # openpi's 200
        make_dexroam_pi05_pre_post_processors(
            DexroamPi05Config.real(
                device="cpu",
                tokenizer_path=str(digit_splitting_tokenizer),
                tokenizer_max_length=200,
            ),
            dataset_stats=policy_stats(),
        )
