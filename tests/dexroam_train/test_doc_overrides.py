"""Every `key=value` that README.md and docs/ show for train, convert and evaluate (in their code
blocks, comments included) is a key of that command's config, and the overrides of each shown
command line compose: a doc that names a wrong key fails here."""

from __future__ import annotations

import re
import shlex
from importlib import resources
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from dexroam_train.cli import config_groups, group_selections, leaf_keys, unknown_key_errors

COMMANDS = {"dexroam_train": "train", "dexroam_train.convert": "convert"}
EVAL_COMMANDS = ("distribution", "smoothness", "replay", "tcs", "offline", "closed_loop")
_COMMAND = re.compile(
    r"(?:accelerate launch(?: [-\w=]+)* -m |python -m )(dexroam_train[\w.]*)\s*(.*)"
)
_OVERRIDE = re.compile(r"^[+~]*[A-Za-z_][\w.@/]*=")
_PLACEHOLDER = re.compile(r"[<>]|\.\.\.")  # <dir>, <robot HDF5 folder>, ...


def _code_blocks(text: str) -> list[str]:
    """The contents of the shell code blocks (```bash, ```sh, ```console or no language)."""
    blocks, current, language = [], None, ""
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            if current is None:
                current, language = [], line.strip()[3:].strip()
            else:
                if language in ("", "bash", "sh", "shell", "console"):
                    blocks.append("\n".join(current) + "\n")
                current = None
        elif current is not None:
            current.append(line)
    return blocks


def _tokens(text: str) -> list[str]:
    try:
        return shlex.split(text, comments=False)
    except ValueError:
        return text.split()


def doc_commands(repo_root: Path) -> list[tuple[str, str, list[str]]]:
    """(file, config name, overrides) per command line shown; a comment line's overrides go to
    the command that follows it in the block (else the one before)."""
    found = []
    files = [repo_root / "README.md", *sorted((repo_root / "docs").glob("*.md"))]
    for path in files:
        for block in _code_blocks(path.read_text()):
            pending: list[str] = []
            first = len(found)
            for line in block.replace("\\\n", " ").splitlines():
                code, _, comment = line.partition("#")
                match = _COMMAND.search(code)
                words = [t for t in _tokens(comment) if _OVERRIDE.match(t)]
                if match is None:
                    pending += words
                    continue
                module, rest = match.groups()
                args = _tokens(rest)
                name = COMMANDS.get(module)
                if module == "dexroam_train.evaluate" and args and args[0] in EVAL_COMMANDS:
                    name, args = f"eval/{args[0]}", args[1:]
                if name is None:
                    continue
                overrides = [a for a in args if _OVERRIDE.match(a)] + pending + words
                found.append((path.name, name, overrides))
                pending = []
            if pending and len(found) > first:  # comments after the block's last command
                found[-1][2].extend(pending)
    return found


def _first_of_sweep(override: str) -> str:
    """`key=a,b,c` (a -m sweep) as its first value, which compose() takes alone."""
    key, _, value = override.partition("=")
    depth, cut = 0, len(value)
    for i, ch in enumerate(value):
        depth += ch in "[{("
        depth -= ch in "]})"
        if ch == "," and depth == 0:
            cut = i
            break
    return f"{key}={value[:cut]}"


def _compose(name: str, overrides: list[str]):
    """The command's config with `overrides`; an evaluation command's file is its own root
    config (evaluate.py reads conf/eval/<command>.yaml as it is)."""
    GlobalHydra.instance().clear()
    try:
        if name.startswith("eval/"):
            directory = resources.files("dexroam_train.conf") / "eval"
            with initialize_config_dir(str(directory), version_base="1.3"):
                return compose(name.split("/", 1)[1], overrides=overrides)
        with initialize_config_module("dexroam_train.conf", version_base="1.3"):
            return compose(name, overrides=overrides)
    finally:
        GlobalHydra.instance().clear()


def test_the_docs_show_commands(repo_root):
    commands = doc_commands(repo_root)
    names = {name for _, name, _ in commands}
    assert {"train", "convert"} <= names and any(n.startswith("eval/") for n in names)
    assert sum(len(o) for _, _, o in commands) > 20  # the parser found the settings


@pytest.mark.parametrize(
    "where, name, overrides",
    doc_commands(Path(__file__).resolve().parents[2]),
    ids=lambda v: v if isinstance(v, str) else None,
)
def test_every_documented_key_exists_and_composes(where, name, overrides):
    groups = config_groups()
    overrides = [_first_of_sweep(o) for o in overrides]
    base = _compose(name, group_selections(overrides, groups))
    container = OmegaConf.to_container(base, resolve=False)
    errors = unknown_key_errors(overrides, container, groups)
    assert not errors, f"{where}: {errors}"
    concrete = [o for o in overrides if not _PLACEHOLDER.search(o)]
    _compose(name, concrete)  # the grammar and the types of the concrete values
    assert leaf_keys(container)
