"""The commands' shared conventions (dexroam_train/cli.py): Hydra's flags anywhere, unknown keys
refused with the nearest valid full path, a `_target_` node's dataclass fields settable."""

import pytest

from dexroam_train.cli import hydra_argv, nearest_key, split_argv, unknown_key_errors

COMPOSED = {
    "train": {"steps": 10, "batch_size": 2},
    "seed": 0,
    "source": {"reader": {"temporal": {"robot_dir": None}}},
    "policy": {"_target_": "dexroam_train.policies.pi05.configuration_pi05.DexroamPi05Config"},
}


def test_hydra_flags_may_stand_anywhere():
    argv = ["a=1", "--cfg", "job", "+b=2", "-m", "--package=x"]
    assert split_argv(argv) == (["--cfg", "job", "-m", "--package=x"], ["a=1", "+b=2"])
    assert hydra_argv(argv) == ["--cfg", "job", "-m", "--package=x", "a=1", "+b=2"]


def test_unknown_keys_appended_or_not_are_named_with_the_nearest_full_path():
    errors = unknown_key_errors(
        ["train.stpes=3", "+sed=1", "++temporal.robot_dir=x", "train.steps=5", "seed=2"],
        COMPOSED,
        groups=(),
    )
    assert len(errors) == 3
    assert "did you mean train.steps=" in errors[0] and "did you mean seed=" in errors[1]
    assert "did you mean source.reader.temporal.robot_dir=" in errors[2]
    assert nearest_key("nothing_like_it", ["train.steps"]) is None


def test_groups_and_target_fields_are_not_unknown():
    overrides = [
        "+experiment=paper_groot",  # a group option
        "policy=pi05",
        "+policy.gradient_checkpointing=true",  # a field of the policy's config class
        "hydra.run.dir=x",
    ]
    assert unknown_key_errors(overrides, COMPOSED, groups=("experiment", "policy")) == []
    bad = unknown_key_errors(["+policy.gradient_checkpointng=true"], COMPOSED, groups=("policy",))
    assert bad and "did you mean policy.gradient_checkpointing=" in bad[0]


@pytest.mark.parametrize(
    "text",
    [
        "drive to the counter, pick up the block and put it in the bin",  # a comma: not a sweep
        "it's [a] = b",
        "a back\\slash, a closing one\\",
        "an escaped quote \\' inside",
    ],
)
def test_quoted_value_is_one_hydra_value_read_back_exactly(text):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from dexroam_train.cli import quoted_value

    override = OverridesParser.create().parse_override(f"task={quoted_value(text)}")
    assert override.value() == text
