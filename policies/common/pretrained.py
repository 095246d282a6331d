"""Loading pretrained weights through an explicit key map, with a report (never silent).

A key map is an ordered list of (source regex, target template) rules: the first rule whose
pattern fully matches a source key renames it (`re.fullmatch` + `expand`, so groups carry layer
indices). A rule with target `None` drops the key on purpose (listed as unused).

`load_with_key_map` then sorts every tensor into exactly one bucket:
- loaded: mapped and shape-compatible, copied into the model;
- reinitialized: mapped but the shape differs (e.g. 53/56-D projections); the model keeps its
  fresh initialization. With `whole_modules` (default) the rest of that module (the bias of a
  re-initialized weight) is re-initialized with it, never half pretrained;
- unused: source keys with no rule, a `None` rule, or a target the model does not have;
- missing: model keys nothing was loaded into (other than the re-initialized ones).
Of the unused ones, `dropped` lists those a `None` rule dropped on purpose; `tied` lists source
keys that are a tied copy (`tied=` patterns, e.g. an LM head tied to the embeddings) of a tensor
already loaded (when the checkpoint saved the tie once, under either name, that one loads).

Strict loading (`strict=True`, or `check_report` on a report): the load FAILS, listing the
offending groups, when a source tensor is unused (other than dropped on purpose, or matching
`allow_unused`), a model tensor keeps its fresh init (missing, not matching `allow_missing`), or
a tensor is re-initialized that `expected_reinit` does not declare. Patterns are regexes matched
in full against source keys (unused) or model keys (missing, re-initialized). A policy's default
declaration is `width_reinit`: its width-dependent modules, each only where this checkpoint's
state / action width differs from the model's (at equal widths a wrong shape fails).
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from torch import Tensor, nn

logger = logging.getLogger(__name__)

KeyRule = tuple[str, str | None]


@dataclass
class LoadReport:
    loaded: list[str] = field(default_factory=list)  # target keys
    reinitialized: list[tuple[str, tuple[int, ...], tuple[int, ...]]] = field(default_factory=list)
    unused: list[str] = field(default_factory=list)  # source keys
    missing: list[str] = field(default_factory=list)  # target keys nothing was loaded into
    renamed: dict[str, str] = field(default_factory=dict)  # source -> target for loaded ones
    dropped: list[str] = field(default_factory=list)  # unused on purpose (a `None` rule)
    tied: list[tuple[str, str]] = field(default_factory=list)  # (source key, target) tied copies

    def summary(self) -> str:
        lines = [
            (
                f"pretrained load: {len(self.loaded)} loaded, {len(self.reinitialized)} re-initialized "
                f"(shape differs), {len(self.unused)} unused ({len(self.dropped)} dropped on purpose), "
                f"{len(self.tied)} tied copies, {len(self.missing)} missing"
            )
        ]
        for key, src, dst in self.reinitialized:
            lines.append(f"  re-initialized {key}: checkpoint {list(src)} vs model {list(dst)}")
        for title, keys in (("unused", self.unused), ("missing", self.missing)):
            if keys:
                shown = ", ".join(keys[:20]) + (
                    f", ... (+{len(keys) - 20})" if len(keys) > 20 else ""
                )
                lines.append(f"  {title}: {shown}")
        return "\n".join(lines)

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2))


class PretrainedLoadError(RuntimeError):
    """A strict pretrained load found tensors outside what the config declares."""


def key_groups(keys: Sequence[str]) -> list[str]:
    """Compact listing, in first-seen order: keys that differ only in layer indices form one group
    with the varying indices written N and a count (`dit.blocks.N.attn.q.weight (x16)`); an index
    that is the same for the whole group stays literal."""
    groups: dict[tuple[str, ...], list[list[str]]] = {}
    for key in keys:
        parts = key.split(".")
        shape = tuple("" if p.isdigit() else p for p in parts)  # "" marks an index position
        groups.setdefault(shape, []).append([p for p in parts if p.isdigit()])
    out = []
    for shape, indices in groups.items():
        columns = [sorted(set(col)) for col in zip(*indices, strict=True)]
        fill = iter(col[0] if len(col) == 1 else "N" for col in columns)
        shown = ".".join(p if p else next(fill) for p in shape)
        out.append(f"{shown} (x{len(indices)})" if len(indices) > 1 else shown)
    return out


def _matches(key: str, patterns: Sequence[str]) -> bool:
    return any(re.fullmatch(p, key) for p in patterns)


def check_report(
    report: LoadReport,
    *,
    expected_reinit: Sequence[str] = (),
    allow_unused: Sequence[str] = (),
    allow_missing: Sequence[str] = (),
    source: str = "checkpoint",
) -> None:
    """Raise `PretrainedLoadError` listing the groups of tensors outside the declared sets."""
    unused = [
        k for k in report.unused if k not in set(report.dropped) and not _matches(k, allow_unused)
    ]
    missing = [k for k in report.missing if not _matches(k, allow_missing)]
    reinit = [k for k, _, _ in report.reinitialized if not _matches(k, expected_reinit)]
    if not (unused or missing or reinit):
        return
    lines = [f"strict pretrained load from {source} failed:"]
    for title, keys in (
        ("checkpoint tensors left unused", unused),
        ("model tensors left at their fresh init (missing from the checkpoint)", missing),
        ("model tensors re-initialized (shape differs) that the config does not declare", reinit),
    ):
        if keys:
            lines.append(f"  {len(keys)} {title}:")
            lines += [f"    {g}" for g in key_groups(keys)]
    shapes = {k: (src, dst) for k, src, dst in report.reinitialized}
    for key in reinit[:8]:
        lines.append(
            f"    {key}: checkpoint {list(shapes[key][0])} vs model {list(shapes[key][1])}"
        )
    lines.append(
        "  (declare them in the config: pretrained_reinit / pretrained_allow_unused / "
        "pretrained_allow_missing regexes, or set pretrained_strict: false)"
    )
    raise PretrainedLoadError("\n".join(lines))


@dataclass(frozen=True)
class WidthDependent:
    """A module whose weight holds a slot width (state or action dimension) on one axis: a width
    that differs from the checkpoint's is the one expected reason to re-initialize it."""

    modules: str  # regex (full match) of the module's model keys, weight and bias
    weight: str  # the model key of its weight
    axis: int  # the weight's axis holding the width


def width_reinit(report: LoadReport, width_dependent: Sequence[WidthDependent]) -> list[str]:
    """The `modules` regexes of those width-dependent modules whose weight this load
    re-initialized because the width differs, and only the width (every other axis equal). A
    re-initialized module whose width matches (another hidden size or slot count) is not among
    them, so a strict load that declares only these fails on it."""
    shapes = {key: (src, dst) for key, src, dst in report.reinitialized}
    explained = []
    for dep in width_dependent:
        if dep.weight not in shapes:
            continue
        src, dst = shapes[dep.weight]
        same_rank = len(src) == len(dst)
        others_equal = same_rank and all(
            s == d for i, (s, d) in enumerate(zip(src, dst, strict=True)) if i != dep.axis
        )
        if others_equal and src[dep.axis] != dst[dep.axis]:
            explained.append(dep.modules)
    return explained


def map_key(key: str, rules: Sequence[KeyRule]) -> tuple[bool, str | None]:
    """(matched, target) for one source key; target None means 'drop on purpose'."""
    for pattern, target in rules:
        m = re.fullmatch(pattern, key)
        if m:
            return True, (m.expand(target) if target is not None else None)
    return False, None


def load_with_key_map(
    model: nn.Module,
    source_state: Mapping[str, Tensor],
    rules: Sequence[KeyRule],
    *,
    strict_unmapped: bool = False,
    whole_modules: bool = True,
    tied: Sequence[str] = (),
    strict: bool = False,
    expected_reinit: Sequence[str] | Callable[[LoadReport], Sequence[str]] = (),
    allow_unused: Sequence[str] = (),
    allow_missing: Sequence[str] = (),
    source_name: str = "checkpoint",
) -> LoadReport:
    """Copy `source_state` into `model` through `rules`, returning the report (also logged).
    `strict=True` checks it with `check_report` (before anything is copied); `expected_reinit`
    may be a function of the report (e.g. `width_reinit`, which needs the shapes it found)."""
    target_state = model.state_dict()
    report = LoadReport()
    to_load: dict[str, Tensor] = {}
    # tied copies last, so that the primary name loads when both were saved
    ordered = sorted(source_state.items(), key=lambda kv: _matches(kv[0], tied))
    for src_key, tensor in ordered:
        matched, dst_key = map_key(src_key, rules)
        if matched and dst_key is None:
            report.dropped.append(src_key)
        if not matched or dst_key is None:
            report.unused.append(src_key)
            continue
        if dst_key not in target_state:
            report.unused.append(src_key)
            continue
        if dst_key in to_load and _matches(src_key, tied):
            _check_tie(src_key, tensor, dst_key, to_load[dst_key])
            report.tied.append((src_key, dst_key))
            continue
        if dst_key in to_load:
            raise ValueError(
                f"key map sends two checkpoint tensors to {dst_key!r} (second: {src_key!r})"
            )
        dst = target_state[dst_key]
        if tuple(tensor.shape) != tuple(dst.shape):
            report.reinitialized.append((dst_key, tuple(tensor.shape), tuple(dst.shape)))
            continue
        to_load[dst_key] = tensor.to(dtype=dst.dtype)
        report.renamed[src_key] = dst_key
    if whole_modules:
        _reinit_siblings(report, to_load, target_state)
    reinit = {k for k, _, _ in report.reinitialized}
    report.loaded = sorted(to_load)
    report.missing = sorted(k for k in target_state if k not in to_load and k not in reinit)
    if strict_unmapped and report.unused:
        raise KeyError(f"checkpoint keys without a rule: {report.unused[:10]}")
    if strict:
        if callable(expected_reinit):
            expected_reinit = expected_reinit(report)
        check_report(
            report,
            expected_reinit=expected_reinit,
            allow_unused=allow_unused,
            allow_missing=allow_missing,
            source=source_name,
        )
    with torch.no_grad():
        model.load_state_dict(to_load, strict=False)
    logger.info(report.summary())
    return report


def _check_tie(src_key: str, tensor: Tensor, dst_key: str, loaded: Tensor) -> None:
    """A tied copy must equal what was loaded (not checkable for meta tensors)."""
    if tuple(tensor.shape) != tuple(loaded.shape):
        raise ValueError(
            f"tied {src_key!r} has shape {list(tensor.shape)}, {dst_key!r} {list(loaded.shape)}"
        )
    if tensor.is_meta or loaded.is_meta:
        return
    if not torch.equal(tensor.to(loaded.dtype), loaded):
        raise ValueError(
            f"{src_key!r} is declared tied to {dst_key!r} but holds other values "
            "(an untied checkpoint): map it explicitly"
        )


def _module_of(key: str) -> str:
    return key.rsplit(".", 1)[0] if "." in key else ""


def _reinit_siblings(
    report: LoadReport, to_load: dict[str, Tensor], target_state: Mapping[str, Tensor]
) -> None:
    """Keep the fresh init for every tensor of a module one of whose tensors was re-initialized."""
    modules = {_module_of(k) for k, _, _ in report.reinitialized}
    for key in [k for k in to_load if _module_of(k) in modules]:
        shape = tuple(target_state[key].shape)
        del to_load[key]
        report.reinitialized.append((key, shape, shape))
        report.renamed = {s: d for s, d in report.renamed.items() if d != key}


def read_state_dict(path: str | Path) -> dict[str, Tensor]:
    """All tensors of a local checkpoint: one .safetensors/.bin/.pt file, or a directory with
    `*.safetensors` shards (HF layout, index file optional)."""
    from safetensors.torch import load_file

    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.safetensors"))
        if not files:
            raise FileNotFoundError(f"no *.safetensors files in {path}")
        state: dict[str, Tensor] = {}
        for f in files:
            state.update(load_file(str(f)))
        return state
    if path.suffix == ".safetensors":
        return load_file(str(path))
    if path.suffix in (".bin", ".pt", ".pth"):
        return torch.load(str(path), map_location="cpu", weights_only=True)
    raise ValueError(f"unsupported checkpoint file {path}")
