"""Safe output: the files of a run are written into a private staging folder and moved into the
output folder only when every one of them is complete.

Where the staging folder is. If the output folder exists, the staging folder is a hidden
subfolder of it (``OUT/.kneelab-tmp-...``), so it is on the same file system as the final files
even when ``OUT`` is a mount point; if it does not exist yet, the staging folder is made beside
it, in the folder where ``OUT`` will be created. Should a move still fail with EXDEV (a bind
mount, an overlay), the files are copied into a staging folder inside ``OUT`` and moved from
there.

The guarantee (all or nothing):

- A new output folder appears by a single rename of the complete staging folder: it exists
  with every file, or not at all.
- Into an existing output folder the files are moved one by one (``os.replace``); every file
  they replace is kept (a hard link, or a rename) until all are in place. An error in the middle
  puts the old files back and removes the new ones, and Ctrl-C, SIGTERM and SIGHUP are held
  during this short section and acted on once it is over (in the main thread: then the command
  stops with the complete new outputs in place, and says so). So the folder holds either the
  old files or the new ones, never a mix.
- A failure or an interruption before the commit leaves the old contents untouched and removes
  the staging folder (and any parent folder created for it).
- Only a SIGKILL, a crash of the machine or a file-system error during the rollback itself can
  leave a mix; a staging folder left behind by a killed process is removed by the next run that
  writes the same output folder. Its name, ``.kneelab-tmp-<name>~<hash>~<pid>~<random>``, carries
  a hash of the output folder's full path and the owner's process id: a folder is removed only
  when both match exactly and that process is gone (the name part is cut to 32 characters, so the
  name fits in NAME_MAX whatever the length of the output folder's name).

Files are created like any other tool's: mode 0666 less the umask (a new output folder: 0777
less the umask).
"""

from __future__ import annotations

import errno
import hashlib
import contextlib
import os
import re
import secrets
import shutil
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import ConfigError, KneelabError

TMP_PREFIX = ".kneelab-tmp-"
_SHORT = 32  # characters of the output folder's name kept in a staging folder's name
_BAD_OUT_ERRNOS = {errno.ENOTDIR, errno.EEXIST, errno.EACCES, errno.EPERM, errno.EROFS, errno.ENAMETOOLONG,
                   errno.ELOOP, errno.ENOENT}

#: output folders committed by this process (the CLI says so if it is interrupted afterwards)
COMMITTED: list[Path] = []


class OutputError(KneelabError):
    """Writing the outputs failed (disk full, file too large, permissions); nothing was replaced."""


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return True  # not a process id we wrote: never treat as dead
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _q(path) -> str:
    return repr(str(path))


def _bad_out(out: Path, why: str) -> ConfigError:
    return ConfigError(f"--out {_q(out)}: {why}")


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        return 255


def check_out_dir(out_dir) -> Path:
    """The output folder as a Path, checked before any work is done: refused (ConfigError) if empty,
    an existing non-folder, a dangling symlink, below a file, too long a name, or not writable."""
    if out_dir is not None and not isinstance(out_dir, (str, os.PathLike)):
        raise ConfigError(f"the output folder must be a path (str or pathlib.Path), got {type(out_dir).__name__} "
                          f"{str(out_dir)[:40]!r}; give the path of a folder, e.g. 'results'")
    if out_dir is None or str(out_dir).strip() == "":
        raise ConfigError("--out is empty; give the path of an output folder, e.g. --out results")
    out = Path(out_dir)
    if "\0" in str(out):
        raise _bad_out(out, "contains a NUL character; give a folder path")
    if os.path.lexists(out):
        if out.is_symlink() and not out.exists():
            raise _bad_out(out, "is a dangling symbolic link; remove it or choose another --out")
        if not out.is_dir():
            raise ConfigError(f"--out {_q(out)} exists and is not a folder; give a folder path")
        if not os.access(out, os.W_OK | os.X_OK):
            raise _bad_out(out, "the folder is not writable; fix its permissions or choose another --out")
        return out
    # a new folder: every missing part must be creatable in the nearest existing ancestor
    ancestor, missing = out, []
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        missing.append(ancestor.name)
        ancestor = ancestor.parent
    if not os.path.lexists(ancestor):  # a relative path with no existing part
        ancestor = Path(".")
    if ancestor.is_symlink() and not ancestor.exists():
        raise _bad_out(out, f"{_q(ancestor)} is a dangling symbolic link; remove it or choose another --out")
    if not ancestor.is_dir():
        raise _bad_out(out, f"{_q(ancestor)} is a file, not a folder; choose another --out")
    limit = _name_max(ancestor)
    for part in missing:
        if len(os.fsencode(part)) > limit:
            raise _bad_out(out, f"the name {part[:40]!r}... is {len(os.fsencode(part))} bytes, more than the "
                                f"{limit} the file system allows; choose a shorter --out")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise _bad_out(out, f"cannot create it: the folder {_q(ancestor)} is not writable; fix its permissions "
                            "or choose another --out")
    return out


# -- staging folder names -------------------------------------------------------------------------
def _key(out: Path) -> str:
    return hashlib.sha256(os.fsencode(os.path.realpath(out))).hexdigest()[:16]


def _short(out: Path) -> str:
    name = os.path.basename(os.path.realpath(out))
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", name)[:_SHORT]


def _stage_name(out: Path) -> str:
    return f"{TMP_PREFIX}{_short(out)}~{_key(out)}~{os.getpid()}~{secrets.token_hex(4)}"


def _stale_owner(entry: str, out: Path, key: str, short: str) -> int | None:
    """The owner pid if ``entry`` is a staging folder of exactly ``out``, else None."""
    if not entry.startswith(TMP_PREFIX):
        return None
    rest = entry[len(TMP_PREFIX):]
    parts = rest.rsplit("~", 3)
    if len(parts) == 4:
        name, k, pid, rnd = parts
        if name == short and k == key and pid.isdigit() and re.fullmatch(r"[0-9a-f]+", rnd):
            return int(pid)
    return None


def _clean_stale(out: Path):
    key, short = _key(out), _short(out)
    parent = out.parent if str(out.parent) else Path(".")
    for folder in (parent, out):
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for e in entries:
            pid = _stale_owner(e.name, out, key, short)
            if pid is None or pid == os.getpid() or _pid_alive(pid):
                continue
            with contextlib.suppress(OSError):  # best effort: a stale folder we cannot remove stays
                if e.is_dir(follow_symlinks=False):
                    shutil.rmtree(e.path, ignore_errors=True)


# -- signals held during the commit ---------------------------------------------------------------
_HELD = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


@contextmanager
def hold_signals():
    """Hold SIGINT, SIGTERM and SIGHUP (their Python handlers) until the block is over, then
    deliver the first that arrived. Outside the main thread it does nothing (the commit's
    rollback still protects the folder)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {}

    def hold(signum, frame):
        pending.append(signum)

    try:
        for s in _HELD:
            prev = signal.getsignal(s)
            if prev in (signal.SIG_IGN, None):
                continue
            old[s] = prev
            signal.signal(s, hold)
        yield
    finally:
        for s, prev in old.items():
            signal.signal(s, prev)
        if pending:
            signal.raise_signal(pending[0])


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):  # a filesystem without directory fsync
            os.fsync(fd)
    finally:
        os.close(fd)


def _oserror(action: str, out: Path, exc: OSError) -> KneelabError:
    msg = f"{action} {_q(out)}: {exc.strerror or exc}"
    if exc.errno in _BAD_OUT_ERRNOS:
        return ConfigError(f"{msg}; choose another --out")
    return OutputError(msg)


class Staged:
    """``with Staged(out) as st: st.write(name, data); ...; st.commit()``: files appear in ``out``
    only at ``commit()``; leaving the block without it removes everything written. ``data`` is
    bytes, a str (written as UTF-8) or a function ``data(fh)`` that writes the file's bytes to the
    binary file ``fh`` (a long file streamed in pieces); ``st.remove(name)`` makes the commit also
    take an old ``name`` out of ``out`` (all or nothing with the rest: a rollback puts it back)."""

    def __init__(self, out_dir):
        self.out = check_out_dir(out_dir)
        self.names: list[str] = []
        self.removed: list[str] = []
        self.tmp: Path | None = None
        self._inside = False  # the staging folder is inside self.out
        self._made: list[Path] = []  # parent folders created for a new output folder
        self._committed = False

    def __enter__(self):
        _clean_stale(self.out)
        try:
            if self.out.is_dir():
                self._inside = True
                self.tmp = self.out / _stage_name(self.out)
                os.mkdir(self.tmp, 0o700)
            else:
                parent = self.out.parent if str(self.out.parent) else Path(".")
                missing = []
                p = parent
                while not os.path.lexists(p) and p != p.parent:
                    missing.append(p)
                    p = p.parent
                parent.mkdir(parents=True, exist_ok=True)
                self._made = missing  # deepest first
                self.tmp = parent / _stage_name(self.out)
                os.mkdir(self.tmp, 0o700)
        except OSError as exc:
            self._remove_made()
            raise _oserror("cannot create the output folder", self.out, exc) from None
        return self

    def write(self, name: str, data) -> None:
        if isinstance(data, str):
            data = data.encode("utf-8")
        path = self.tmp / name
        try:
            with open(path, "wb") as fh:
                if callable(data):
                    data(fh)
                else:
                    fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise OutputError(f"could not write {str(self.out / name)!r}: {exc.strerror or exc}; nothing was replaced") from None
        self.names.append(name)
        if name in self.removed:
            self.removed.remove(name)

    def remove(self, name: str) -> None:
        """At the commit, take the file ``name`` out of the output folder if it is there (a folder
        of that name is left alone)."""
        if name not in self.names and name not in self.removed:
            self.removed.append(name)

    # -- commit --------------------------------------------------------------------------------------
    def commit(self) -> list[Path]:
        with hold_signals():
            if not self._inside and not os.path.lexists(self.out):
                done = self._commit_new()
                if done is not None:
                    return done
            return self._commit_into()

    def _done(self) -> list[Path]:
        self._committed = True
        COMMITTED.append(self.out)
        return [self.out / n for n in self.names]

    def _commit_new(self) -> list[Path] | None:
        """The whole staging folder becomes the output folder by one rename; None if that cannot
        be done (the folder appeared meanwhile, or EXDEV): then the files are moved one by one."""
        try:
            os.chmod(self.tmp, 0o777 & ~_umask())
            os.rename(self.tmp, self.out)
        except OSError as exc:
            if exc.errno in (errno.EXDEV, errno.EEXIST, errno.ENOTEMPTY, errno.EBUSY, errno.EISDIR, errno.ENOTDIR):
                with contextlib.suppress(OSError):
                    os.chmod(self.tmp, 0o700)
                return None
            raise _oserror("could not create the output folder", self.out, exc) from None
        self.tmp = None
        _fsync_dir(self.out.parent if str(self.out.parent) else Path("."))
        return self._done()

    def _restage_inside(self) -> None:
        """Copy the staged files into a staging folder inside the output folder (same file system)."""
        new = self.out / _stage_name(self.out)
        try:
            os.mkdir(new, 0o700)
            for name in self.names:
                shutil.copyfile(self.tmp / name, new / name)
                with open(new / name, "rb+") as fh:
                    os.fsync(fh.fileno())
        except OSError as exc:
            shutil.rmtree(new, ignore_errors=True)
            raise OutputError(f"could not stage the files in {_q(self.out)}: {exc.strerror or exc}; nothing was replaced") from None
        except BaseException:
            shutil.rmtree(new, ignore_errors=True)
            raise
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp, self._inside = new, True

    def _commit_into(self) -> list[Path]:
        try:
            if not os.path.lexists(self.out):
                self.out.mkdir(parents=True)
                self._made.insert(0, self.out)  # removed again if the commit does not complete
        except OSError as exc:
            raise _oserror("cannot create the output folder", self.out, exc) from None
        for name in self.names:  # check every target before replacing any
            target = self.out / name
            if target.is_dir():
                raise ConfigError(f"{str(target)!r} is a folder; remove it or choose another --out (nothing was replaced)")
        if not self._inside:
            self._restage_inside()
        backup = self.tmp / ".old"
        try:
            os.mkdir(backup, 0o700)
        except OSError as exc:
            raise OutputError(f"could not write in {_q(self.out)}: {exc.strerror or exc}; nothing was replaced") from None
        steps: list[tuple[str, bool]] = []  # (name, an old file was kept in backup)
        current = None
        try:
            for name in self.names:
                current = name
                target = self.out / name
                kept = False
                if os.path.lexists(target):
                    try:
                        os.link(target, backup / name, follow_symlinks=False)
                    except OSError:
                        os.replace(target, backup / name)
                    kept = True
                steps.append((name, kept))
                try:
                    os.replace(self.tmp / name, target)
                except OSError as exc:
                    if exc.errno == errno.EXDEV:  # cannot happen from inside the folder; say so plainly
                        raise OutputError(f"could not move {name!r} into {_q(self.out)}: {exc.strerror}") from None
                    raise
            for name in self.removed:  # into the backup: a rollback moves it back like a replaced file
                current = name
                target = self.out / name
                if os.path.lexists(target) and not target.is_dir():
                    os.replace(target, backup / name)
                    steps.append((name, True))
            current = None
        except BaseException as exc:
            self._rollback(steps, backup)
            if isinstance(exc, OSError):
                raise OutputError(f"could not move {current!r} into {_q(self.out)}: {exc.strerror or exc}; "
                                  "the old files were put back") from None
            raise
        _fsync_dir(self.out)
        return self._done()

    def _rollback(self, steps, backup: Path) -> None:
        for name, kept in reversed(steps):
            target = self.out / name
            with contextlib.suppress(OSError):  # roll back as much as the filesystem lets us
                if kept:
                    os.replace(backup / name, target)
                elif os.path.lexists(target) and not os.path.lexists(self.tmp / name):
                    os.unlink(target)  # a new file where there was none: remove it

    def _remove_made(self) -> None:
        for p in self._made:  # deepest first; only if still empty
            try:
                os.rmdir(p)
            except OSError:
                break
        self._made = []

    def __exit__(self, *exc):
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        if not self._committed:
            self._remove_made()
        return False


def write_all(out_dir, files: dict) -> list[Path]:
    """Write every ``{name: bytes|str}`` into ``out_dir`` all-or-nothing (see the module docstring)."""
    with Staged(out_dir) as st:
        for name, data in files.items():
            st.write(name, data)
        return st.commit()
