"""GR00T-style prompt of an empty task: the N1.7 release's processor puts the (formalized) task
text as it is into the chat turn, so an empty task gives an empty text after the images; LeRobot
0.7's `groot` processor substitutes "perform the task" instead (docs/policy_groot.md says why
the release's choice is the one here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dexroam_train.policies.common.tokenizer import build_tiny_tokenizer
from dexroam_train.policies.groot.processor_groot import GrootPromptTokenizerStep

VIEWS = ("<|vision_start|>" + "<|image_pad|>" * 3 + "<|vision_end|>") * 2


@pytest.fixture(scope="module")
def prompt_step(tmp_path_factory) -> GrootPromptTokenizerStep:
    tok = Path(tmp_path_factory.mktemp("tok"))
    build_tiny_tokenizer(chat=True).save_pretrained(tok)
    return GrootPromptTokenizerStep(tokenizer_name=str(tok), tokens_per_image=3)


@pytest.mark.parametrize("task", ["", "?!.", None])
def test_an_empty_task_is_an_empty_text_after_the_images(prompt_step, task) -> None:
    # "?!." formalizes to nothing (N1.7 drops every character but letters, digits, space, _)
    assert prompt_step.prompt(task) == f"<|im_start|>user\n{VIEWS}<|im_end|>\n"


def test_the_empty_prompt_is_not_lerobots_substitute(prompt_step) -> None:
    from lerobot.policies.groot.utils import prepare_n1_7_language_batch

    lerobot_text = prepare_n1_7_language_batch("", 1, formalize_language=True)
    assert lerobot_text == ["perform the task"]  # LeRobot 0.7.1's substitute for an empty task
    assert prompt_step.prompt("") != prompt_step.prompt(lerobot_text[0])
    # in a batch the empty row is left-padded like any shorter prompt: images, then no text
    ids, mask = prompt_step.encode(["", "open the drawer"])
    assert int(mask[0].sum()) < int(mask[1].sum())
    row = ids[0, mask[0].bool()].tolist()
    assert prompt_step.tokenizer.decode(row) == f"<|im_start|>user\n{VIEWS}<|im_end|>\n"
