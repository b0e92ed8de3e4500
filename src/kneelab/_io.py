"""Safe output: every file of a run is written into a private temporary folder beside the target
folder, and only when all of them are complete are they moved into place (``os.replace``, one
rename per file). A failure or an interruption before that leaves the old contents whole; the
temporary folder is removed, and one left behind by a killed process (its name carries the
process id) is removed by the next run that writes to the same folder.

Files are created like any other tool's: mode 0666 less the umask.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .errors import ConfigError, KneelabError

TMP_PREFIX = ".kneelab-tmp-"


class OutputError(KneelabError):
    """Writing the outputs failed (disk full, file too large, permissions); nothing was replaced."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def check_out_dir(out_dir) -> Path:
    """The output folder as a Path, refused if empty or an existing non-folder."""
    if out_dir is None or str(out_dir).strip() == "":
        raise ConfigError("--out is empty; give the path of an output folder, e.g. --out results")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} exists and is not a folder; give a folder path")
    return out


def _clean_stale(out: Path):
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        return
    stem = f"{TMP_PREFIX}{out.name}-"
    for p in parent.iterdir():
        if p.name.startswith(stem):
            pid = p.name[len(stem):].split("-", 1)[0]
            if pid.isdigit() and not _pid_alive(int(pid)):
                shutil.rmtree(p, ignore_errors=True)


class Staged:
    """``with Staged(out) as st: st.write(name, data); ...; st.commit()``: files appear in ``out``
    only at ``commit()``; leaving the block without it removes everything written."""

    def __init__(self, out_dir):
        self.out = check_out_dir(out_dir)
        self.names: list[str] = []
        self.tmp: Path | None = None

    def __enter__(self):
        _clean_stale(self.out)
        parent = self.out.parent if str(self.out.parent) else Path(".")
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{self.out.name}-{os.getpid()}-", dir=parent))
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {str(self.out)!r}: {exc.strerror or exc}") from None
        return self

    def write(self, name: str, data) -> None:
        if isinstance(data, str):
            data = data.encode("utf-8")
        path = self.tmp / name
        try:
            with open(path, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise OutputError(f"could not write {str(self.out / name)!r}: {exc.strerror or exc}; nothing was replaced") from None
        self.names.append(name)

    def commit(self) -> list[Path]:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create the output folder {str(self.out)!r}: {exc.strerror or exc}") from None
        for name in self.names:  # check every target before replacing any
            target = self.out / name
            if target.is_dir():
                raise ConfigError(f"{str(target)!r} is a folder; remove it or choose another --out (nothing was replaced)")
        written = []
        for name in self.names:
            try:
                os.replace(self.tmp / name, self.out / name)
            except OSError as exc:
                raise OutputError(f"could not move {name!r} into {str(self.out)!r}: {exc.strerror or exc}") from None
            written.append(self.out / name)
        return written

    def __exit__(self, *exc):
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
        return False


def write_all(out_dir, files: dict) -> list[Path]:
    """Write every ``{name: bytes|str}`` into ``out_dir`` all-or-nothing (see the module docstring)."""
    with Staged(out_dir) as st:
        for name, data in files.items():
            st.write(name, data)
        return st.commit()
