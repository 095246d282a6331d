"""Every stock `lerobot-train` command written in README.md and docs/*.md parses with LeRobot
0.7.1's own command-line parsing (`lerobot.configs.parser.wrap`, as `lerobot-train` runs it,
plugin discovery included): no flag LeRobot no longer knows (e.g. `--wandb.*`), the project's
policy type, pyav decoding, and the Trackio tracker off (it is on by default and `trackio` is
not installed with this project). The README's command is also run: groot/test_lerobot_train.py."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MUST_HAVE_ONE = ["README.md", "docs/policy_groot.md", "docs/policy_pi05.md"]
# these, and any other markdown file of the documentation with a line starting `lerobot-train`
DOCUMENTS = sorted(
    set(MUST_HAVE_ONE)
    | {
        str(doc.relative_to(ROOT))
        for doc in (ROOT / "docs").glob("*.md")
        if re.search(r"^\s*lerobot-train ", doc.read_text(), flags=re.M)
    }
)


def _parse_like_lerobot_train(args: list[str], monkeypatch):
    from lerobot.configs import parser
    from lerobot.configs.train import TrainPipelineConfig

    def parsed(cfg):
        return cfg

    parsed.__annotations__ = {"cfg": TrainPipelineConfig}  # what `wrap` reads the class from
    monkeypatch.setattr(sys, "argv", ["lerobot-train", *args])
    return parser.wrap()(parsed)()


@pytest.mark.parametrize("document", DOCUMENTS)
def test_documented_lerobot_train_commands_parse_with_tracking_off(
    document: str, lerobot_train_commands, monkeypatch
) -> None:
    commands = lerobot_train_commands(document)
    assert commands, f"{document}: no lerobot-train command in a code block"
    for command in commands:
        assert "--policy.discover_packages_path=dexroam_train.policies" in command, command
        cfg = _parse_like_lerobot_train(command[1:], monkeypatch)
        assert cfg.policy.type in ("dexroam_groot", "dexroam_pi05"), command
        assert cfg.trackio.enable is False, f"{document}: {' '.join(command)}"
        assert cfg.dataset.video_backend == "pyav" and cfg.policy.push_to_hub is False


def test_a_stale_flag_is_refused_by_the_same_parsing(monkeypatch) -> None:
    args = [
        "--policy.discover_packages_path=dexroam_train.policies",
        "--policy.type=dexroam_groot",
        "--dataset.repo_id=local/x",
        "--wandb.enable=false",  # LeRobot 0.7 replaced wandb by trackio
    ]
    with pytest.raises(SystemExit):
        _parse_like_lerobot_train(args, monkeypatch)
