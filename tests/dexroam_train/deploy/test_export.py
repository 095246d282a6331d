"""Export: a real tiny policy checkpoint (as training writes it) -> bundle -> the deployment runtime
gives the same actions as the original policy; bundle contents, the model card template,
atomicity, integrity, no Hydra/training imports on the load path, one-line CLI errors."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from dexroam_train.core.action_space import ActionSpace
from dexroam_train.core import layout
from dexroam_train.deploy.export import export_bundle, find_pretrained_dir
from dexroam_train.export import main
from dexroam_train.policies.bundle import BundleError
from dexroam_train.policies.runtime import load_bundle

POLICY_TYPES = ["dexroam_pi05", "dexroam_groot"]


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_bundle_reproduces_the_original_policy(policy_type, tmp_path, deploy_kit):
    ck = deploy_kit.checkpoint(policy_type)
    out = tmp_path / "bundle"
    main([str(ck["run_dir"]), str(out)])  # the CLI, on the run directory (finds checkpoints/last)
    bundle = load_bundle(out, device="cpu")
    for seed in (0, 1):
        obs = deploy_kit.observation(seed)
        expected = deploy_kit.reference_actions(ck["policy"], ck["pre"], ck["post"], obs, seed=seed)
        got = bundle.infer(obs, seed=seed)
        assert got["actions"].shape == (deploy_kit.HORIZON, layout.ACTION_DIM)
        np.testing.assert_array_equal(got["actions"], expected)
    # a different seed gives a different chunk (the comparison above is not vacuous)
    assert not np.allclose(bundle.infer(obs, seed=5)["actions"], expected)
    # commands are the decoder's output on the returned actions, in the recorded action mode
    assert bundle.metadata["action_mode"] == "absolute"
    cmd = ActionSpace("absolute").decode(got["actions"], obs[layout.STATE_KEY]).to_dict()
    np.testing.assert_allclose(got["commands"]["arm_left"], cmd["arm_left"])
    np.testing.assert_allclose(got["commands"]["base_path"], cmd["base_path"])


def test_compiled_bundle_gives_the_eager_actions(deploy_kit):
    """load_bundle(compile_backend=...) runs the compiled sampling step (aot_eager here: the
    Dynamo capture of the GPU path without a C++ build) and returns the eager chunk."""
    out = deploy_kit.bundle("dexroam_pi05")
    eager = load_bundle(out, device="cpu")
    compiled = load_bundle(out, device="cpu", compile_backend="aot_eager")
    assert compiled.policy.config.compile_sampling and not eager.policy.config.compile_sampling
    obs = deploy_kit.observation(3)
    np.testing.assert_allclose(
        compiled.infer(obs, seed=3)["actions"],
        eager.infer(obs, seed=3)["actions"],
        atol=1e-5,
        rtol=1e-5,
    )
    assert compiled.policy.model.denoise_step.compiled is not None


@pytest.mark.parametrize("policy_type", POLICY_TYPES)
def test_bfloat16_bundle_is_close_to_float32(policy_type, deploy_kit):
    out = deploy_kit.bundle(policy_type)
    fp32 = load_bundle(out, device="cpu")
    bf16 = load_bundle(out, device="cpu", dtype="bfloat16")
    dtypes = {p.dtype for p in bf16.policy.parameters()}
    assert torch.bfloat16 in dtypes
    obs = deploy_kit.observation(4)
    a32, a16 = fp32.infer(obs, seed=4)["actions"], bf16.infer(obs, seed=4)["actions"]
    assert a16.dtype == np.float32 and np.isfinite(a16).all()
    scale = np.abs(a32).max()
    assert np.abs(a16 - a32).max() < 0.05 * scale + 1e-3  # bf16 rounding, not a different policy
    assert not np.array_equal(a16, a32)  # the cast happened
    with pytest.raises(BundleError, match="float16"):
        load_bundle(out, device="cpu", dtype="float16")


def test_bundle_contents_and_model_card(deploy_kit):
    out = deploy_kit.bundle("dexroam_pi05")
    names = {p.name for p in out.iterdir()}
    for required in (
        "model.safetensors",
        "config.json",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
        "normalization_stats.json",
        "action_layout.json",
        "train_config.json",
        "bundle.json",
        "README.md",
        "manifest.json",
    ):
        assert required in names, required
    assert not [n for n in out.parent.iterdir() if n.name.startswith(f".{out.name}.tmp-")]
    meta = json.loads((out / "bundle.json").read_text())
    assert meta["policy_type"] == "dexroam_pi05" and meta["horizon"] == deploy_kit.HORIZON
    assert meta["n_parameters"] > 1000
    act_layout = json.loads((out / "action_layout.json").read_text())
    assert (
        act_layout["action"] == ActionSpace.parse("absolute").describe()["action"]
    )  # the fixture trained absolute actions
    # the mode is recorded once, in config.json (bundle.json and action_layout.json do not
    # repeat it)
    assert json.loads((out / "config.json").read_text())["action_mode"] == "absolute"
    assert "action_mode" not in meta and "action_mode" not in act_layout
    stats = json.loads((out / "normalization_stats.json").read_text())
    assert any(stats["policy_preprocessor.json"]) and any(stats["policy_postprocessor.json"])
    manifest = json.loads((out / "manifest.json").read_text())["files"]
    assert set(manifest) == names - {"manifest.json"}
    card = (out / "README.md").read_text()
    assert (
        "dexroam_pi05" in card and "pretrain_cotrain_ft" in card and "| 24:33 | arm_left |" in card
    )
    assert "absolute (action_mode=absolute)" in card and "robot_dataset" in card
    assert "python -m dexroam_train.serve" in card
    assert "- optimizer: `torch.optim.AdamW` lr=`0.0001`" in card  # from the typed config
    assert "- steps: `10` (stage 1: `1000`)" in card
    train_cfg = json.loads((out / "train_config.json").read_text())
    assert train_cfg["recipe"]["name"] == "pretrain_cotrain_ft"
    assert json.loads((out / "bundle.json").read_text())["trained_with"] == "dexroam-train"


def test_load_path_imports_neither_hydra_nor_training(tmp_path, deploy_kit):
    """A fresh interpreter loads the bundle and infers; sys.modules must stay free of Hydra,
    omegaconf and dexroam_train.training; its actions equal the original policy's."""
    out = deploy_kit.bundle("dexroam_pi05")
    npy = tmp_path / "actions.npy"
    obs_file = tmp_path / "obs.npz"
    obs = deploy_kit.observation(3)
    np.savez(obs_file, **{k: v for k, v in obs.items() if k != "task"})
    code = textwrap.dedent(f"""
        import json, sys
        import numpy as np
        from dexroam_train.policies.runtime import load_policy
        data = np.load({str(obs_file)!r})
        obs = {{k: data[k] for k in data.files}}
        obs["task"] = {obs["task"]!r}
        b = load_policy({str(out)!r}, device="cpu")
        np.save({str(npy)!r}, b.infer(obs, seed=3)["actions"])
        bad = sorted(m for m in sys.modules if m.split(".")[0] in ("hydra", "omegaconf")
                     or m.startswith("dexroam_train.training"))
        print("FORBIDDEN=" + json.dumps(bad))
        print("OURS=" + json.dumps(sorted(m for m in sys.modules if m.startswith("dexroam_train"))))
    """)
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )
    assert res.returncode == 0, res.stderr[-3000:]
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("FORBIDDEN="))
    assert json.loads(line.split("=", 1)[1]) == []
    # of the project, only the deployment surface: policies, layout, geometry, action space and
    # decoder and the runtime (not the export code, the servers or the wire codec)
    ours = json.loads(
        next(ln for ln in res.stdout.splitlines() if ln.startswith("OURS=")).split("=", 1)[1]
    )
    allowed = {
        "dexroam_train",
        "dexroam_train.core",
        "dexroam_train.core.action_space",
        "dexroam_train.core.layout",
        "dexroam_train.core.geometry",
    }
    assert "dexroam_train.policies.pi05.modeling_pi05" in ours
    assert [
        m for m in ours if m not in allowed and not m.startswith("dexroam_train.policies")
    ] == []
    ck = deploy_kit.checkpoint("dexroam_pi05")
    expected = deploy_kit.reference_actions(ck["policy"], ck["pre"], ck["post"], obs, seed=3)
    np.testing.assert_array_equal(np.load(npy), expected)


def test_corrupted_bundle_is_refused(tmp_path, deploy_kit):
    import shutil

    src = deploy_kit.bundle("dexroam_pi05")
    broken = tmp_path / "broken"
    shutil.copytree(src, broken)
    original = (broken / "config.json").read_text()
    cfg = json.loads(original)
    cfg["chunk_size"] = 7
    (broken / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(BundleError, match=r"config.json: (size|sha256) differs"):
        load_bundle(broken)
    cfg["chunk_size"], cfg["n_action_steps"] = 8, 8  # same length, other content
    edited = json.dumps(cfg)
    if len(edited) == len(original):
        (broken / "config.json").write_text(edited)
        with pytest.raises(BundleError, match=r"config.json: sha256 differs"):
            load_bundle(broken)
    (broken / "config.json").write_text(original)
    (broken / "tokenizer_extra.json").write_text("{}")  # a file added after export
    with pytest.raises(BundleError, match=r"files not in manifest.json.*tokenizer_extra.json"):
        load_bundle(broken)
    (broken / "tokenizer_extra.json").unlink()
    manifest = json.loads((broken / "manifest.json").read_text())
    (broken / "manifest.json").write_text(json.dumps({**manifest, "files": {}}))
    with pytest.raises(BundleError, match="incomplete manifest"):
        load_bundle(broken)
    (broken / "manifest.json").write_text(json.dumps(manifest))
    load_bundle(broken)  # restored: loads again
    (broken / "model.safetensors").unlink()
    with pytest.raises(BundleError, match="model.safetensors: listed in manifest.json but missing"):
        load_bundle(broken, verify=True)
    with pytest.raises(BundleError, match="not an export bundle"):
        load_bundle(tmp_path)


def test_export_errors_and_atomic_overwrite(tmp_path, capsys, deploy_kit):
    ck = deploy_kit.checkpoint("dexroam_pi05")
    pretrained = find_pretrained_dir(ck["run_dir"])
    assert pretrained.name == "pretrained_model" and pretrained.parent.name == "000010"
    with pytest.raises(BundleError, match="does not exist"):
        export_bundle(tmp_path / "nope", tmp_path / "b")
    with pytest.raises(BundleError, match="no config.json"):
        export_bundle(tmp_path, tmp_path / "b")
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("x")
    with pytest.raises(BundleError, match="already exists"):
        export_bundle(pretrained, existing)
    assert (existing / "keep.txt").exists()
    # a failing check leaves the old bundle untouched and no temporary directory behind
    bad_ckpt = tmp_path / "bad_ckpt"
    import shutil

    shutil.copytree(pretrained, bad_ckpt)
    spec = json.loads((bad_ckpt / "policy_preprocessor.json").read_text())
    spec["steps"][0]["registry_name"] = "no_such_step"  # loads nowhere: the check must catch it
    (bad_ckpt / "policy_preprocessor.json").write_text(json.dumps(spec))
    with pytest.raises(
        BundleError, match="bad_ckpt: the exported bundle failed its load-and-infer"
    ):
        export_bundle(bad_ckpt, existing, overwrite=True)
    (bad_ckpt / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(BundleError, match=r"model.safetensors: not a readable safetensors file"):
        export_bundle(bad_ckpt, existing, overwrite=True)
    assert (existing / "keep.txt").exists()
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []
    # --overwrite replaces atomically; the mode is the checkpoint's, as trained
    s = export_bundle(pretrained, existing, overwrite=True, check=False)
    assert s.action_mode == "absolute"
    assert json.loads((existing / "config.json").read_text())["action_mode"] == "absolute"
    assert not (existing / "keep.txt").exists() and (existing / "manifest.json").exists()
    with pytest.raises(SystemExit):
        main([str(tmp_path / "nope"), str(tmp_path / "b2")])
    assert "does not exist" in capsys.readouterr().err


def test_bundle_is_self_contained_with_a_local_tokenizer(tmp_path, deploy_kit):
    """A checkpoint naming a local tokenizer directory and a pretrained-init directory (as a
    real-size run would): the bundle carries its own tokenizer copy, drops the init path, and
    still loads and reproduces the policy after the original tokenizer directory is gone."""
    import shutil

    from dexroam_train.policies.common.tokenizer import load_tokenizer

    ck = deploy_kit.checkpoint("dexroam_pi05")
    src = tmp_path / "ckpt"
    shutil.copytree(find_pretrained_dir(ck["run_dir"]), src)
    tok_dir = tmp_path / "paligemma_tokenizer"
    load_tokenizer("builtin:tiny").save_pretrained(str(tok_dir))
    cfg = json.loads((src / "config.json").read_text())
    cfg["tokenizer_path"] = str(tok_dir)
    cfg["pretrained_weights_path"] = str(tmp_path / "pi05_base")
    (src / "config.json").write_text(json.dumps(cfg))
    spec = json.loads((src / "policy_preprocessor.json").read_text())
    patched = 0
    for step in spec["steps"]:
        if "tokenizer_path" in step.get("config", {}):
            step["config"]["tokenizer_path"] = str(tok_dir)
            patched += 1
    assert patched == 1
    (src / "policy_preprocessor.json").write_text(json.dumps(spec))

    out = tmp_path / "bundle"
    export_bundle(src, out)
    shutil.rmtree(tok_dir)
    meta = json.loads((out / "bundle.json").read_text())
    assert meta["bundled_tokenizer"] is True and (out / "tokenizer").is_dir()
    assert meta["config_rewrites"]["config.json:tokenizer_path"] == str(tok_dir)
    bundled_cfg = json.loads((out / "config.json").read_text())
    assert (
        bundled_cfg["pretrained_weights_path"] is None
        and bundled_cfg["tokenizer_path"] == "tokenizer"
    )
    bundle = load_bundle(out, device="cpu")
    assert bundle.policy.config.tokenizer_path == str(out / "tokenizer")
    obs = deploy_kit.observation(5)
    expected = deploy_kit.reference_actions(ck["policy"], ck["pre"], ck["post"], obs, seed=5)
    np.testing.assert_array_equal(bundle.infer(obs, seed=5)["actions"], expected)


def test_training_records_are_read_typed(tmp_path, deploy_kit, caplog):
    """dexroam-train's train_config.yaml (the typed config) and stock lerobot-train's
    train_config.json each give the card's training lines; an unreadable one costs only those
    lines (a warning naming the file and the key), not the export."""
    import shutil

    ck = deploy_kit.checkpoint("dexroam_pi05")
    src = tmp_path / "ckpt"
    shutil.copytree(find_pretrained_dir(ck["run_dir"]), src)
    (src / "train_config.yaml").unlink()
    lerobot_cfg = {
        "steps": 3000,
        "batch_size": 4,
        "seed": 1,
        "optimizer": {"type": "adamw", "lr": 2.5e-5, "weight_decay": 1e-10},
        "scheduler": {"type": "cosine_decay_with_warmup", "num_warmup_steps": 1000},
        "dataset": {"repo_id": "local/robot", "root": "/d/robot"},
    }
    (src / "train_config.json").write_text(json.dumps(lerobot_cfg))
    export_bundle(src, tmp_path / "from_lerobot", check=False)
    card = (tmp_path / "from_lerobot" / "README.md").read_text()
    assert "- trained with stock lerobot-train" in card and "- learning rate: `2.5e-05`" in card
    assert "- dataset: `local/robot` at `/d/robot`" in card
    meta = json.loads((tmp_path / "from_lerobot" / "bundle.json").read_text())
    assert meta["trained_with"] == "lerobot-train"

    (src / "train_config.json").unlink()
    from omegaconf import OmegaConf

    broken = OmegaConf.create(deploy_kit.train_config(src, "dexroam_pi05"))
    broken.train.steps = "many"
    (src / "train_config.yaml").write_text(OmegaConf.to_yaml(broken))
    with caplog.at_level("WARNING"):
        export_bundle(src, tmp_path / "unreadable", check=False)
    assert "train_config.yaml" in caplog.text and "train.steps" in caplog.text
    card = (tmp_path / "unreadable" / "README.md").read_text()
    assert "No readable training config in the checkpoint" in card


def test_the_action_mode_is_the_policy_configs_field(tmp_path):
    """config.json's typed action_mode is the one record; without it (an earlier trainer) the
    export is refused by name, never guessed (absolute actions decoded as relative send the arms
    to wrong targets)."""
    from dexroam_train.deploy.export import recorded_action_mode

    where = tmp_path / "config.json"
    assert recorded_action_mode({"type": "dexroam_pi05", "action_mode": "absolute"}, where) == (
        "absolute"
    )
    with pytest.raises(BundleError, match=r"config.json: no field 'action_mode'.*earlier"):
        recorded_action_mode({"type": "dexroam_pi05"}, where)
    with pytest.raises(BundleError, match=r"config.json: action_mode must be one of .*'delta'"):
        recorded_action_mode({"action_mode": "delta"}, where)


def test_model_card_comes_from_the_shipped_template(deploy_kit):
    """The card's wording is package data (templates/model_card.md), every placeholder filled."""
    from importlib import resources

    from dexroam_train.deploy.model_card import load_template

    template = resources.files("dexroam_train.deploy").joinpath("templates", "model_card.md")
    text = template.read_text()
    assert "${policy_type} deployment bundle" in text and "${action_rows}" in text
    assert load_template().template == text
    card = (deploy_kit.bundle("dexroam_pi05") / "README.md").read_text()
    assert "$" not in card.replace("$ ", "")  # no placeholder left
    assert card.startswith("# dexroam_pi05 deployment bundle")
    assert "action mode: `absolute` (config.json `action_mode`" in card
    assert "| arm_left | pose9 | absolute (action_mode=absolute) |" in card
    # the static wording of the template is in the card as written there
    assert "Robot side: openpi's `WebsocketClientPolicy` or Isaac-GR00T's `PolicyClient`" in card


def test_runtime_loads_a_plain_checkpoint_too(tmp_path, deploy_kit):
    """load_policy on a pretrained_model/ dir (no manifest): same actions and commands as the
    bundle, the mode read from config.json's action_mode field; a contradicting explicit mode is
    refused; a checkpoint saved before the field existed needs the mode given to decode."""
    import shutil

    from dexroam_train.policies.runtime import load_policy

    ck = deploy_kit.checkpoint("dexroam_pi05")
    pretrained = find_pretrained_dir(ck["run_dir"])
    obs = deploy_kit.observation(6)
    plain = load_policy(pretrained, device="cpu")
    assert not plain.is_bundle and plain.action_mode == "absolute"
    assert plain.horizon == deploy_kit.HORIZON
    bundle = load_policy(deploy_kit.bundle("dexroam_pi05"), device="cpu")
    expected = bundle.infer(obs, seed=6)
    got = plain.infer(obs, seed=6)
    np.testing.assert_array_equal(got["actions"], expected["actions"])
    np.testing.assert_allclose(got["commands"]["arm_left"], expected["commands"]["arm_left"])
    for path in (pretrained, deploy_kit.bundle("dexroam_pi05")):
        with pytest.raises(BundleError, match="records action_mode 'absolute', not 'relative'"):
            load_policy(path, device="cpu", action_mode="relative")
    old = tmp_path / "old_checkpoint"
    shutil.copytree(pretrained, old)
    cfg = json.loads((old / "config.json").read_text())
    del cfg["action_mode"]
    (old / "config.json").write_text(json.dumps(cfg))
    # a config.json of an earlier trainer (no action_mode) is refused by name, never guessed
    with pytest.raises(BundleError, match=r"old_checkpoint/config.json: no field 'action_mode'"):
        load_policy(old, device="cpu", action_mode="absolute")
    # batched: the step offline evaluation runs on dataset batches
    batch = bundle.to_batch(obs)
    assert bundle.predict_batch(batch, seed=6).shape == (1, deploy_kit.HORIZON, layout.ACTION_DIM)


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["/no/such/checkpoint", "/tmp/x"], "does not exist"),
        (["a"], "the following arguments are required: out"),
        (["a", "b", "--action-mode", "relative"], "unrecognized arguments: --action-mode"),
        (["a", "b", "--frobnicate"], "unrecognized arguments: --frobnicate"),
    ],
)
def test_export_cli_bad_command_line_is_one_line_and_exit_2(argv, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err
