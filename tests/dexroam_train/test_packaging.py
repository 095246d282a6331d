"""The built wheel installs everything under the one namespace `dexroam_train` (issue 2 item 1):
no top-level `policies`/`eval`/`data_adapters`/`conf`, Hydra configs shipped, imports resolve
from the installed copy (not from the source tree). The wheel is installed into a throwaway venv."""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

SOURCES = (
    "pyproject.toml",
    "README.md",
    "dexroam_train",
    "data_adapters",
    "policies",
    "eval",
    "sim",
    "conf",
    "client",
)
GENERIC = ("policies", "eval", "data_adapters", "sim", "conf")


def _build_wheel(tmp_path: Path, repo: Path) -> Path:
    # Build from a copy (of the checkout `repo`): the shared working tree's build/ dir is left alone.
    src = tmp_path / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        path = repo / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        elif path.exists():
            shutil.copy2(path, src / name)
    dist = tmp_path / "dist"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(dist),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (wheel,) = dist.glob("dexroam_train-*.whl")
    return wheel


def test_wheel_layout_and_imports_from_installed_copy(tmp_path, repo_root):
    wheel = _build_wheel(tmp_path, repo_root)
    names = zipfile.ZipFile(wheel).namelist()
    top_level = {n.split("/")[0] for n in names}
    for generic in GENERIC:
        assert generic not in top_level, f"wheel ships a top-level {generic!r}"
    assert {n for n in top_level if not n.endswith(".dist-info")} == {"dexroam_train"}
    for required in (
        "dexroam_train/conf/convert.yaml",
        "dexroam_train/conf/convert/source/dexroam_hdf5.yaml",
        "dexroam_train/data_adapters/dexroam_hdf5.py",
        "dexroam_train/data_adapters/lerobot_writer.py",
        "dexroam_train/data_adapters/alignment/action_semantic.py",
        "dexroam_train/policies/__init__.py",
        "dexroam_train/eval/__init__.py",
        "dexroam_train/client/codec.py",  # client/dexroam_client, the light client's wire codec
        "dexroam_train/deploy/templates/model_card.md",
    ):
        assert required in names, required
    # every config and asset ships (the yaml-only conf groups are data, not packages: setuptools
    # warns about them, so check that none is dropped)
    for folder, installed in (
        ("conf", "conf"),
        ("dexroam_train/core/assets", "core/assets"),
    ):
        for path in (repo_root / folder).rglob("*"):
            if path.suffix in (".yaml", ".yml", ".urdf", ".json"):
                rel = path.relative_to(repo_root / folder).as_posix()
                assert f"dexroam_train/{installed}/{rel}" in names, (
                    f"{folder}/{rel} not in the wheel"
                )

    venv = _throwaway_venv(tmp_path, wheel)
    python = venv / "bin" / "python"
    site = _purelib(python)
    for generic in GENERIC:
        assert not (site / generic).exists()

    probe = (
        "import json, importlib, importlib.resources as r\n"
        "mods = ['dexroam_train', 'dexroam_train.policies', 'dexroam_train.eval',"
        " 'dexroam_train.data_adapters.alignment', 'dexroam_train.conf',"
        " 'dexroam_train.data_adapters.dexroam_hdf5', 'dexroam_train.convert',"
        " 'dexroam_train.core.layout', 'dexroam_train.sim']\n"
        "out = {m: importlib.import_module(m).__file__ for m in mods}\n"
        "out['yaml'] = r.files('dexroam_train.conf').joinpath('convert.yaml').is_file()\n"
        "generic = []\n"
        "for g in ('policies', 'eval', 'data_adapters', 'sim', 'conf'):\n"
        "    try:\n"
        "        importlib.import_module(g)\n"
        "        generic.append(g)\n"
        "    except ModuleNotFoundError:\n"
        "        pass\n"
        "out['generic'] = generic\n"
        "print(json.dumps(out))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    run = subprocess.run(
        [str(python), "-c", probe],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    files = json.loads(run.stdout.strip().splitlines()[-1])
    assert files.pop("yaml") is True
    assert files.pop("generic") == []  # no top-level policies/eval/... importable
    for module, file in files.items():
        assert Path(file).resolve().is_relative_to(site.resolve()), (module, file)

    # the console script of the wheel runs the Hydra app from the installed package
    # (pkg:// config path and the source group)
    cfg = subprocess.run(
        [str(venv / "bin" / "dexroam-convert"), "--cfg", "job", "input=x", "output=y"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert cfg.returncode == 0, cfg.stderr[-3000:]
    assert "DexRoamHDF5Reader" in cfg.stdout
    assert "not available" not in cfg.stderr


def _throwaway_venv(tmp_path: Path, wheel: Path) -> Path:
    """A fresh venv with only the wheel installed; the third-party dependencies (lerobot, torch,
    ... : too large to install per test run) come from this environment's site-packages through
    a .pth path line, which adds the directory without running its .pth hooks, so this
    checkout's editable-install finder stays out and `dexroam_train` can only come from the
    wheel."""
    venv = tmp_path / "venv"
    subprocess.run(
        [sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300
    )
    python = venv / "bin" / "python"
    # install before the dependency path exists: pip then sees (and touches) only the new venv
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--no-deps",
            "--no-index",
            "-q",
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (_purelib(python) / "_outer_dependencies.pth").write_text("\n".join(deps) + "\n")
    return venv


def _purelib(python: Path) -> Path:
    """The site-packages directory of the interpreter `python`."""
    code = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    out = subprocess.run([str(python), "-c", code], capture_output=True, text=True, check=True)
    return Path(out.stdout.strip())
