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
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Mapping, Sequence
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

    def summary(self) -> str:
        lines = [
            (f"pretrained load: {len(self.loaded)} loaded, {len(self.reinitialized)} re-initialized "
             f"(shape differs), {len(self.unused)} unused, {len(self.missing)} missing")
        ]
        for key, src, dst in self.reinitialized:
            lines.append(f"  re-initialized {key}: checkpoint {list(src)} vs model {list(dst)}")
        for title, keys in (("unused", self.unused), ("missing", self.missing)):
            if keys:
                shown = ", ".join(keys[:20]) + (f", ... (+{len(keys) - 20})" if len(keys) > 20 else "")
                lines.append(f"  {title}: {shown}")
        return "\n".join(lines)

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2))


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
) -> LoadReport:
    """Copy `source_state` into `model` through `rules`, returning the report (also logged)."""
    target_state = model.state_dict()
    report = LoadReport()
    to_load: dict[str, Tensor] = {}
    for src_key, tensor in source_state.items():
        matched, dst_key = map_key(src_key, rules)
        if not matched or dst_key is None:
            report.unused.append(src_key)
            continue
        if dst_key not in target_state:
            report.unused.append(src_key)
            continue
        if dst_key in to_load:
            raise ValueError(f"key map sends two checkpoint tensors to {dst_key!r} (second: {src_key!r})")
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
    with torch.no_grad():
        model.load_state_dict(to_load, strict=False)
    logger.info(report.summary())
    return report


def _module_of(key: str) -> str:
    return key.rsplit(".", 1)[0] if "." in key else ""


def _reinit_siblings(report: LoadReport, to_load: dict[str, Tensor], target_state: Mapping[str, Tensor]) -> None:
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
