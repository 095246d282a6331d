"""Tokenizers: an offline byte-level BPE for tiny configs, and the real one from a local path.

No hub access exists here, so tiny configs build their tokenizer at construction time with the
`tokenizers` library from a fixed built-in corpus (deterministic: same corpus, same vocab); it
is byte-level, so any task text encodes without unknown tokens. It carries the special tokens
both policies need (pad/bos/eos and the Qwen-VL style vision markers). Real configs load
`AutoTokenizer.from_pretrained(local_dir, local_files_only=True)`.

`builtin:tiny-chat` is the same tokenizer with Qwen's chat markers (`<|im_start|>`, `<|im_end|>`)
and `QWEN_VL_CHAT_TEMPLATE`, for the GR00T N1.7 prompt (a chat-formatted user turn).
"""

from __future__ import annotations

from pathlib import Path

from transformers import AutoTokenizer, PreTrainedTokenizerBase, PreTrainedTokenizerFast

BUILTIN = "builtin:tiny"
BUILTIN_CHAT = "builtin:tiny-chat"
PAD, BOS, EOS, UNK = "<pad>", "<bos>", "<eos>", "<unk>"
# Qwen-VL style image markers; the GR00T-style policy inserts image tokens between them.
VISION_START, IMAGE_PAD, VISION_END = "<|vision_start|>", "<|image_pad|>", "<|vision_end|>"
SPECIAL_TOKENS = (PAD, BOS, EOS, UNK, VISION_START, IMAGE_PAD, VISION_END)
IM_START, IM_END = "<|im_start|>", "<|im_end|>"
CHAT_TOKENS = (IM_START, IM_END)

# How the Qwen2-VL / Qwen3-VL chat templates render user turns of images and text (no system
# turn is added): "<|im_start|>user\n" + per image "<|vision_start|><|image_pad|><|vision_end|>"
# + text + "<|im_end|>\n". Used when a tokenizer has no template of its own.
QWEN_VL_CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}"
    "{% else %}{% for part in message['content'] %}"
    "{% if part['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif part['type'] == 'text' %}{{ part['text'] }}{% endif %}"
    "{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)

_CORPUS_TASKS = (
    "pick up the cup and place it on the table",
    "open the drawer and put the bottle inside",
    "walk to the shelf, grasp the box with both hands and carry it to the cart",
    "turn around, push the door open and go through",
    "wipe the table with the towel",
    "hand over the tool from the left hand to the right hand",
    "pour water from the kettle into the mug",
    "fold the cloth and put it in the basket",
    "press the elevator button and wait",
    "pick the fruit from the bowl and drop it in the bag",
)


def builtin_corpus() -> list[str]:
    """The fixed training corpus: manipulation tasks, pi0.5-style prompts with discretized
    state values 0..255, digits and punctuation."""
    lines = list(_CORPUS_TASKS)
    for i, task in enumerate(_CORPUS_TASKS):
        state = " ".join(str((i * 37 + k * 11) % 256) for k in range(32))
        lines.append(f"Task: {task}, State: {state};\nAction: ")
    lines.append(" ".join(str(v) for v in range(256)))
    lines.append(
        "0123456789 .,;:!?-_()[]{}'\"/\\ ABCDEFGHIJKLMNOPQRSTUVWXYZ abcdefghijklmnopqrstuvwxyz"
    )
    return lines


def build_tiny_tokenizer(
    vocab_size: int = 512, model_max_length: int = 512, *, chat: bool = False
) -> PreTrainedTokenizerFast:
    """Train a byte-level BPE on the built-in corpus and wrap it as a PreTrainedTokenizerFast.
    `chat=True` adds Qwen's chat markers as special tokens (after the vision markers, whose ids
    stay 4, 5, 6) and the Qwen-VL chat template."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers

    tok = Tokenizer(models.BPE(unk_token=None))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=list(SPECIAL_TOKENS) + (list(CHAT_TOKENS) if chat else []),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(builtin_corpus(), trainer=trainer)
    extra = [VISION_START, IMAGE_PAD, VISION_END] + (list(CHAT_TOKENS) if chat else [])
    wrapped = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token=PAD,
        bos_token=BOS,
        eos_token=EOS,
        unk_token=UNK,
        additional_special_tokens=extra,
        model_max_length=model_max_length,
        padding_side="right",
    )
    if chat:
        wrapped.chat_template = QWEN_VL_CHAT_TEMPLATE
    return wrapped


def load_tokenizer(name_or_path: str, *, vocab_size: int = 512) -> PreTrainedTokenizerBase:
    """`builtin:tiny` -> the offline tiny tokenizer; anything else is a LOCAL directory holding a
    saved tokenizer (never downloaded)."""
    if name_or_path == BUILTIN:
        return build_tiny_tokenizer(vocab_size=vocab_size)
    if name_or_path == BUILTIN_CHAT:
        return build_tiny_tokenizer(vocab_size=vocab_size, chat=True)
    path = Path(name_or_path)
    if not path.is_dir():
        raise FileNotFoundError(
            f"tokenizer path {name_or_path!r} is not a local directory (no hub access); save one "
            f"with tokenizer.save_pretrained(dir) or use {BUILTIN!r}"
        )
    return AutoTokenizer.from_pretrained(str(path), local_files_only=True)
