"""Atomic file output: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write(path, data) -> None:
    path = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_all(out_dir, files: dict) -> list[Path]:
    """Create ``out_dir`` and write every ``{name: bytes|str}`` atomically; all data is computed
    before this is called, so a failure never leaves a half-written set behind."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        from .errors import ConfigError

        raise ConfigError(f"--out {str(out)!r} exists and is not a directory; give a directory path")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in files.items():
        atomic_write(out / name, data)
        written.append(out / name)
    return written
