"""Writing files so that a crash leaves the old file or the new one, never half of one.

Every file a run, a comparison, a campaign or a report writes goes through here (or
through `atomic_path`, which this module hands on from `terrains.atomic`: one guarantee,
stated and tested there).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from terrains.atomic import atomic_path

__all__ = ["atomic_path", "write_json_atomic", "write_npz_atomic", "write_text_atomic"]


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` (its folder is created) through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temporary:
        temporary.write_text(text)


def write_json_atomic(path: Path, document: Any) -> None:
    """Write ``document`` as JSON; NaN and infinity are refused (a metric is a number or null)."""
    write_text_atomic(path, json.dumps(document, indent=1, allow_nan=False) + "\n")


def write_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    """Write a compressed ``.npz`` through a temporary file and a rename."""
    with atomic_path(path, suffix=".npz") as temporary:
        np.savez_compressed(temporary, **arrays)
