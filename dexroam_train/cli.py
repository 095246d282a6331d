"""Command-line conventions shared by every entry point (docs/cli.md).

- Settings are Hydra-grammar `key=value` overrides (train, convert, evaluate); export, serve and
  report take flags. Hydra's own flags (`--help`, `--cfg job`, `-m`, ...) may stand anywhere on
  the line (`hydra_argv` moves them in front, where Hydra looks for them).
- An override may only set a key the config has: `+key=value` / `++key=value` that would add a
  key which is not a config group is refused like any other unknown key, naming the key and the
  nearest valid full path (`unknown_key_errors`), so a typo never trains or converts with the
  setting silently ignored.
- Exit status: 0 done; 2 the command line, a setting or an input is wrong (one line on stderr,
  no traceback); 1 a failure while running; 130 interrupted (Ctrl-C / SIGTERM).
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from collections.abc import Iterable, Sequence
from typing import Any, NoReturn

OK, RUNTIME_FAILURE, USAGE_ERROR, INTERRUPTED = 0, 1, 2, 130

# Hydra's flags and whether each takes a value (hydra/_internal/utils.py get_args_parser)
_HYDRA_FLAGS = {
    "--help": False,
    "-h": False,
    "--hydra-help": False,
    "--version": False,
    "--resolve": False,
    "--multirun": False,
    "-m": False,
    "--shell-completion": False,
    "-sc": True,
    "--cfg": True,
    "-c": True,
    "--package": True,
    "-p": True,
    "--info": False,
    "-i": False,
    "--run": False,
    "-r": False,
    "--config-path": True,
    "-cp": True,
    "--config-name": True,
    "-cn": True,
    "--config-dir": True,
    "-cd": True,
    "--experimental-rerun": True,
}


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is a single line (`prog: error: ... (see --help)`)."""

    def error(self, message: str) -> NoReturn:
        fail(f"{self.prog}: error: {message} (see --help)")


def fail(line: str) -> NoReturn:
    print(line.replace("\n", " "), file=sys.stderr, flush=True)
    raise SystemExit(USAGE_ERROR)


def quoted_value(text: str) -> str:
    """`text` as one Hydra override value: quoted, so that commas, brackets or '=' in it (a task
    instruction such as "drive to the counter, pick up the block ...") are not a sweep, a list or
    a key."""
    # Hydra reads a backslash as an escape only before a quote (or the closing one)
    escaped = re.sub(r"(\\*)'", lambda m: 2 * m.group(1) + "\\'", text)
    escaped = re.sub(r"(\\+)$", lambda m: 2 * m.group(1), escaped)
    return f"'{escaped}'"


def split_argv(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(Hydra's flags with their values, the `key=value` overrides), each in its order."""
    flags, overrides = [], []
    items = list(argv)
    i = 0
    while i < len(items):
        arg = items[i]
        name = arg.split("=", 1)[0] if arg.startswith("-") else None
        if name in _HYDRA_FLAGS:
            flags.append(arg)
            takes_value = _HYDRA_FLAGS[name] and "=" not in arg
            if takes_value and i + 1 < len(items):
                flags.append(items[i + 1])
                i += 1
        else:
            overrides.append(arg)
        i += 1
    return flags, overrides


def hydra_argv(argv: Sequence[str]) -> list[str]:
    """Hydra's flags (with their values) first, the overrides after: Hydra reads its flags only
    before the overrides, a user may write them anywhere."""
    flags, overrides = split_argv(argv)
    return flags + overrides


def leaf_keys(tree: Any, prefix: str = "") -> list[str]:
    """Every full key path of a (container) config: `train.steps`, `data.robot.roots`, ..."""
    keys = []
    if isinstance(tree, dict):
        for name, value in tree.items():
            path = f"{prefix}{name}"
            keys.append(path)
            keys += leaf_keys(value, path + ".")
    return keys


def target_fields(tree: Any, prefix: str = "") -> list[str]:
    """The full paths of the fields of every `_target_` node's class (a dataclass): a policy's
    LeRobot config fields may be set whether or not its YAML lists them."""
    import dataclasses

    keys: list[str] = []
    if not isinstance(tree, dict):
        return keys
    target = tree.get("_target_")
    if isinstance(target, str) and "." in target:
        import importlib

        module, _, name = target.rpartition(".")
        try:
            cls = getattr(importlib.import_module(module), name, None)
        except ImportError:  # not importable here: its YAML keys only
            cls = None
        if isinstance(cls, type) and dataclasses.is_dataclass(cls):
            keys += [f"{prefix}{f.name}" for f in dataclasses.fields(cls)]
    for name, value in tree.items():
        keys += target_fields(value, f"{prefix}{name}.")
    return keys


def nearest_key(key: str, valid: Iterable[str]) -> str | None:
    """The valid full path closest to `key` (a typo, or a path missing its prefix)."""
    valid = list(valid)
    tails = [v for v in valid if v.endswith("." + key)]  # temporal.robot_dir -> source...
    if tails:
        return min(tails, key=len)
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    return close[0] if close else None


def unknown_key_errors(
    overrides: Sequence[str], composed: dict, groups: Iterable[str]
) -> list[str]:
    """One message per override (`key=...`, `+key=...`, `++key=...`) whose key `composed` (the
    config composed with only the group selections, as a container) does not have, unless it
    names a config group (`policy=pi05`, `+experiment=paper_groot`) or Hydra's own settings."""
    valid = set(leaf_keys(composed)) | set(target_fields(composed))
    groups = set(groups)
    errors = []
    for override in overrides:
        if "=" not in override or override.startswith("~"):
            continue
        key = override.split("=", 1)[0].lstrip("+")
        if _is_group(key, groups) or key.startswith("hydra.") or key in valid:
            continue
        hint = nearest_key(key, valid)
        errors.append(
            f"unknown key {key!r} (in {override!r})"
            + (f"; did you mean {hint}=...?" if hint else "")
            + " (--cfg job lists every key)"
        )
    return errors


def _is_group(key: str, groups: set[str]) -> bool:
    return key.split("@", 1)[0] in groups


def group_selections(overrides: Sequence[str], groups: Iterable[str]) -> list[str]:
    """The overrides that select or add config group options (`policy=pi05`, `+experiment=x`)."""
    groups = set(groups)
    return [o for o in overrides if "=" in o and _is_group(o.split("=", 1)[0].lstrip("+"), groups)]


def config_groups(config_module: str = "dexroam_train.conf") -> set[str]:
    """The config group names of the packaged configs (folders holding YAML options), relative
    to the config root and to its `convert/` search path."""
    from importlib import resources

    groups: set[str] = set()
    root = resources.files(config_module)

    def walk(node: Any, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir() and not child.name.startswith("__"):
                name = f"{prefix}{child.name}"
                if any(c.name.endswith(".yaml") for c in child.iterdir()):
                    groups.add(name)
                walk(child, name + "/")

    walk(root, "")
    groups |= {g.split("/", 1)[1] for g in groups if g.startswith("convert/")}
    return groups


def refuse_unknown_keys(config_name: str, overrides: Sequence[str], prog: str) -> None:
    """Exit 2 (one line per key, with the nearest valid full path) when an override names a key
    the config does not have, appended (`+key=`) or not. The config is composed with only the
    group selections, so every other key must already be in it."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    if not any("=" in o for o in overrides):
        return
    groups = config_groups()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module("dexroam_train.conf", version_base="1.3"):
            composed = compose(config_name, overrides=group_selections(overrides, groups))
    except Exception:  # noqa: BLE001  (a bad plain override: Hydra itself reports it next)
        return
    finally:
        GlobalHydra.instance().clear()
    container = OmegaConf.to_container(composed, resolve=False)
    errors = unknown_key_errors(overrides, container, groups)
    if errors:
        for line in errors:
            print(f"{prog}: error: {line}", file=sys.stderr)
        raise SystemExit(USAGE_ERROR)


def compose_settings(config_name: str, overrides: Sequence[str], prog: str, config_dir=None):
    """A command's settings: `config_name` of the packaged configs (or of `config_dir`) with
    Hydra-grammar overrides; an unknown key (appended or not) or a bad override exits 2."""
    from hydra import compose, initialize_config_dir, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf

    bad = [o for o in overrides if "=" not in o and not o.startswith("~")]
    if bad:
        fail(f"{prog}: error: arguments must be key=value, got {bad} (see --help)")
    GlobalHydra.instance().clear()
    init = (
        initialize_config_dir(str(config_dir), version_base="1.3")
        if config_dir is not None
        else initialize_config_module("dexroam_train.conf", version_base="1.3")
    )
    try:
        with init:
            defaults = OmegaConf.to_container(compose(config_name), resolve=False)
            errors = unknown_key_errors(overrides, defaults, groups=())
            if errors:
                fail(f"{prog}: error: " + "; ".join(errors))
            return compose(config_name, overrides=list(overrides))
    except HydraException as exc:  # a grammar error
        fail(f"{prog}: error: {exc}")
    finally:
        GlobalHydra.instance().clear()
