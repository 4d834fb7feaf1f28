"""Output: NetCDF datasets and figures."""

from __future__ import annotations

import tempfile
from pathlib import Path


def check_writable(folder: str | Path, what: str) -> None:
    """A `ValueError` naming `what` and `folder` unless a file can be made in the existing `folder`."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise ValueError(f"{what}: cannot write in {folder} ({e.strerror or e})") from None
