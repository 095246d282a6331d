"""The one numpy/pathlib -> JSON conversion used by every JSON the project writes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def to_jsonable(value: Any) -> Any:
    """Recursively turn dict keys into str, tuples into lists, numpy scalars/arrays into Python
    numbers/lists and paths into str, so `json.dumps` accepts metrics and metadata as they come."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    return value
