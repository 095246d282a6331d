"""Bundle file names, the manifest (sha256 + size of every file) and `bundle.json` reading.

numpy-free and torch-free: checking a bundle needs nothing but the standard library.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

BUNDLE_FORMAT = "dexroam-bundle"
BUNDLE_VERSION = 1
MANIFEST = "manifest.json"
BUNDLE_META = "bundle.json"
PREPROCESSOR = "policy_preprocessor.json"
POSTPROCESSOR = "policy_postprocessor.json"
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
ACTION_LAYOUT = "action_layout.json"
BUNDLED_TOKENIZER = "tokenizer"


class BundleError(RuntimeError):
    """A checkpoint or bundle that cannot be exported / loaded; names the file."""


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(directory: Path) -> dict:
    files = {}
    for p in sorted(directory.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            rel = p.relative_to(directory).as_posix()
            files[rel] = {"sha256": sha256(p), "bytes": p.stat().st_size}
    manifest = {"format": BUNDLE_FORMAT, "version": BUNDLE_VERSION, "files": files}
    (directory / MANIFEST).write_text(json.dumps(manifest, indent=2))
    return manifest


def verify_manifest(directory: Path) -> None:
    """Every listed file present with its size and sha256, and no file that is not listed (a
    tokenizer or processor file dropped in later would change what loads)."""
    manifest_path = directory / MANIFEST
    if not manifest_path.is_file():
        raise BundleError(f"{directory}: no {MANIFEST}; not an export bundle")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as e:
        raise BundleError(f"{manifest_path}: not valid JSON ({e})") from e
    listed = manifest.get("files", {})
    on_disk = {
        p.relative_to(directory).as_posix()
        for p in directory.rglob("*")
        if p.is_file() and p.name != MANIFEST
    }
    for required in (BUNDLE_META, CONFIG, WEIGHTS):
        if required not in listed:
            raise BundleError(f"{manifest_path}: does not list {required} (incomplete manifest)")
    extra = sorted(on_disk - set(listed))
    if extra:
        raise BundleError(
            f"{directory}: files not in {MANIFEST} (added after export?): {extra[:5]}"
        )
    for rel, entry in listed.items():
        p = directory / rel
        if not p.is_file():
            raise BundleError(f"{p}: listed in {MANIFEST} but missing")
        if "bytes" in entry and p.stat().st_size != int(entry["bytes"]):
            raise BundleError(f"{p}: size differs from {MANIFEST} (corrupted or edited)")
        if sha256(p) != entry["sha256"]:
            raise BundleError(f"{p}: sha256 differs from {MANIFEST} (corrupted or edited)")


def read_bundle_meta(directory: Path) -> dict:
    """`bundle.json` of an export bundle, format-checked; BundleError names what is wrong."""
    directory = Path(directory)
    if not directory.is_dir():
        raise BundleError(f"{directory}: not a directory (expected an export bundle)")
    meta_path = directory / BUNDLE_META
    if not meta_path.is_file():
        raise BundleError(
            f"{directory}: no {BUNDLE_META}; not an export bundle (python -m dexroam_train.export)"
        )
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as e:
        raise BundleError(f"{meta_path}: not valid JSON ({e})") from e
    if meta.get("format") != BUNDLE_FORMAT or int(meta.get("version", 0)) > BUNDLE_VERSION:
        raise BundleError(
            f"{meta_path}: format {meta.get('format')}/{meta.get('version')} "
            "not readable by this version"
        )
    return meta
