"""`--help` of every entry point answers without importing torch, LeRobot or transformers
(the heavy libraries are imported after the arguments are parsed). Timings: bench/cli_help.py."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dexroam_train.__main__ import ENTRY_MODULES as ENTRY_POINTS

HEAVY = ("torch", "lerobot", "transformers")


@pytest.mark.parametrize("module", ENTRY_POINTS)
def test_help_does_not_import_heavy_libraries(module):
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", module, "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage" in proc.stdout.lower() or "python -m" in proc.stdout, proc.stdout[:500]
    imported = {
        line.rsplit("|", 1)[-1].strip()
        for line in proc.stderr.splitlines()
        if line.startswith("import time:")
    }
    assert "dexroam_train" in imported  # -X importtime did report the imports
    assert not [h for h in HEAVY if h in imported], sorted(h for h in HEAVY if h in imported)


def test_training_help_lists_the_groups_a_user_picks():
    """The config groups and their options, the optimizer and scheduler among them; the
    structured-config schemas the group files start from are not options."""
    proc = subprocess.run(
        [sys.executable, "-m", "dexroam_train", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    groups = proc.stdout.split("== Configuration groups ==", 1)[1].split("== Config ==", 1)[0]
    assert "optimizer: adamw" in groups and "scheduler: policy_preset, warmup_cosine" in groups
    assert "recipe: cotrain, pretrain_cotrain_ft, pretrain_ft, robot_only" in groups
    assert "schema" not in groups
