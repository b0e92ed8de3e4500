"""Where an output came from: the ``provenance`` block of every JSON file kneelab writes
(``metrics.json``, ``table3.json``, tune's ``summary.json``, ``provenance.json`` of a stability
map) and the one ``Provenance:`` line at the end of every ``report.md``.

:func:`provenance` returns, as plain JSON data:

- ``kneelab``: the version; ``git_commit`` (40 hex digits) and ``git_dirty`` (true/false) when
  kneelab is imported from a git checkout, else null. The commit is read from the checkout's
  files (``.git/HEAD``, its ref, ``packed-refs``; a worktree's ``.git`` file is followed) without
  running git; only ``git_dirty`` asks ``git status`` (2 s at most), and only in a checkout.
- ``python`` (version and implementation), ``packages`` (numpy, numba, llvmlite, scipy,
  matplotlib, cma, pymoo: the installed versions, null when one is missing);
- ``command``: the command line (``kneelab simulate ... --out ...`` for the CLI, else the
  Python program's ``sys.argv``), as one shell-quoted string;
- ``date_utc``: when the block was made, ISO 8601 in UTC to the second (``SOURCE_DATE_EPOCH``,
  the reproducible-builds convention, replaces the clock when it is set to a whole number);
- ``platform``, ``machine``, ``cpu_count``: the operating system and processor; no host name.

Nothing here fails: what cannot be found is null. The date and the command differ from run to
run, so two runs of the same scenario differ in their provenance only: :func:`without` removes it
from a JSON text or a report before comparing outputs (the tests and ``scripts/fingerprints.py``
do). Nothing else kneelab reads (``Result.from_dir``, tune's ``--resume``) looks at it.
"""

from __future__ import annotations

import contextvars
import datetime
import functools
import json
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

KEY = "provenance"  #: the key of the block in every JSON file
LINE_PREFIX = "Provenance: "  #: how the line of a report.md starts
PACKAGES = ("numpy", "numba", "llvmlite", "scipy", "matplotlib", "cma", "pymoo")
FIELDS = ("kneelab", "git_commit", "git_dirty", "python", "packages", "command", "date_utc", "platform", "machine",
          "cpu_count")  #: the block's keys, in order

_COMMAND: contextvars.ContextVar = contextvars.ContextVar("kneelab_command", default=None)


def set_command(argv) -> contextvars.Token:
    """Record the command line of the CLI (``kneelab`` followed by ``argv``) for the outputs it
    writes; returns the token for :func:`reset_command`."""
    return _COMMAND.set(["kneelab", *(str(a) for a in argv)])


def reset_command(token) -> None:
    _COMMAND.reset(token)


def command_line() -> str:
    """The command being run, shell-quoted: the CLI's, else the Python program's ``sys.argv``."""
    argv = _COMMAND.get()
    if argv is None:
        argv = [sys.executable or "python", *(sys.argv or [])]
    try:
        return shlex.join(str(a) for a in argv)
    except Exception:  # noqa: BLE001 - never fail for a record
        return " ".join(map(str, argv))


def _date_utc() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    when = None
    if epoch.isdigit():
        try:
            when = datetime.datetime.fromtimestamp(int(epoch), datetime.timezone.utc)
        except (OverflowError, OSError, ValueError):
            when = None
    if when is None:
        when = datetime.datetime.now(datetime.timezone.utc)
    return when.replace(microsecond=0).isoformat().replace("+00:00", "Z")


def _version(dist: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except Exception:  # noqa: BLE001 - missing or broken metadata
        return None


def _checkout(start: Path) -> Path | None:
    """The root of the git checkout holding ``start`` (kneelab's source, ``src/kneelab``), or None:
    the folder two levels up must have a ``.git`` and kneelab's ``pyproject.toml``."""
    try:
        root = start.resolve().parents[1]
        return root if (root / ".git").exists() and (root / "pyproject.toml").is_file() else None
    except (OSError, IndexError, RuntimeError):
        return None


def _git_dir(root: Path) -> tuple[Path, Path] | None:
    """(this checkout's git folder, the common one): a worktree's ``.git`` is a file naming its folder."""
    g = root / ".git"
    if g.is_file():
        text = g.read_text(encoding="utf-8", errors="replace").strip()
        if not text.startswith("gitdir:"):
            return None
        g = Path(text[len("gitdir:"):].strip())
        if not g.is_absolute():
            g = (root / g).resolve()
    if not g.is_dir():
        return None
    common = g
    cd = g / "commondir"
    if cd.is_file():
        c = Path(cd.read_text(encoding="utf-8", errors="replace").strip())
        common = c if c.is_absolute() else (g / c).resolve()
    return g, common


_SHA = re.compile(r"[0-9a-f]{40}")


def read_commit(root: Path) -> str | None:
    """The commit checked out in the git checkout ``root``, read from its files (no git process)."""
    try:
        dirs = _git_dir(root)
        if dirs is None:
            return None
        g, common = dirs
        head = (g / "HEAD").read_text(encoding="utf-8", errors="replace").strip()
        for _ in range(5):  # a symbolic ref may point at another one
            if _SHA.fullmatch(head):
                return head
            if not head.startswith("ref:"):
                return None
            ref = head[4:].strip()
            for base in (g, common):
                f = base / ref
                if f.is_file():
                    head = f.read_text(encoding="utf-8", errors="replace").strip()
                    break
            else:
                packed = common / "packed-refs"
                if not packed.is_file():
                    return None
                for line in packed.read_text(encoding="utf-8", errors="replace").splitlines():
                    parts = line.split()
                    if len(parts) == 2 and parts[1] == ref and _SHA.fullmatch(parts[0]):
                        return parts[0]
                return None
        return None
    except (OSError, ValueError):
        return None


def _dirty(root: Path) -> bool | None:
    """Whether tracked files differ from the commit (``git status``), or None without git."""
    git = shutil.which("git")
    if git is None:
        return None
    try:
        r = subprocess.run([git, "-C", str(root), "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, timeout=2, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    return bool(r.stdout.strip()) if r.returncode == 0 else None


@functools.lru_cache(maxsize=1)
def _static() -> dict:
    """What does not change while this process runs (the commit may, but that would be a new run)."""
    root = _checkout(Path(__file__).parent)
    commit = read_commit(root) if root is not None else None
    return {
        "kneelab": getattr(sys.modules.get("kneelab"), "__version__", None) or _version("kneelab"),
        "git_commit": commit,
        "git_dirty": _dirty(root) if commit is not None else None,
        "python": f"{platform.python_version()} ({platform.python_implementation()})",
        "packages": {name: _version(name) for name in PACKAGES},
    }


def _safe(fn, default=None):
    try:
        return fn()
    except Exception:  # noqa: BLE001 - a record never stops an output from being written
        return default


def provenance() -> dict:
    """The provenance block (module doc): a new dict, its keys :data:`FIELDS` in that order."""
    static = _safe(_static, {})
    out = {
        "kneelab": static.get("kneelab"),
        "git_commit": static.get("git_commit"),
        "git_dirty": static.get("git_dirty"),
        "python": static.get("python"),
        "packages": dict(static.get("packages") or {}),
        "command": _safe(command_line),
        "date_utc": _safe(_date_utc),
        "platform": _safe(platform.platform),
        "machine": _safe(platform.machine),
        "cpu_count": _safe(os.cpu_count),
    }
    return out


def stamped(payload: dict, block: dict | None = None) -> dict:
    """``payload`` with the provenance block as its last key (a new dict; ``payload`` unchanged)."""
    return {**payload, KEY: provenance() if block is None else block}


def line(block: dict | None = None) -> str:
    """The provenance as the one Markdown line that ends a report.md (starts with :data:`LINE_PREFIX`)."""
    b = provenance() if block is None else block
    commit = b.get("git_commit")
    where = ""
    if commit:
        where = f" (commit {commit[:12]}{', modified' if b.get('git_dirty') else ''})"
    pk = b.get("packages") or {}
    versions = ", ".join(f"{n} {v}" for n, v in pk.items() if v)
    cmd = str(b.get("command") or "").replace("\n", "\\n").replace("\r", "\\r")
    return (f"{LINE_PREFIX}kneelab {b.get('kneelab')}{where}; Python {b.get('python')}; {versions}; "
            f"command `` {cmd} ``; {b.get('date_utc')}; {b.get('platform')}, {b.get('cpu_count')} CPU(s).")


def with_line(report: str, block: dict | None = None) -> str:
    """``report`` (a report.md's text) ending in a blank line and :func:`line`."""
    return report.rstrip("\n") + "\n\n" + line(block) + "\n"


def json_text(block: dict | None = None) -> str:
    """``provenance.json``: the block alone, ``{"provenance": {...}}``."""
    return json.dumps(stamped({}, block), indent=2) + "\n"


def _json(text: str):
    """``json.loads(text)``, or None for text that is not JSON."""
    try:
        return json.loads(text)
    except ValueError:
        return None


def without(text) -> str:
    """``text`` (a JSON file's or a report.md's, str or bytes) with its provenance removed: the
    JSON's top-level ``provenance`` key, the last one as kneelab writes it, cut out of the text so
    that every other byte stays as it was written (else the rest written again, two-space indent),
    or the report's final ``Provenance:`` line and the blank line before it (a report that ended
    without a newline gets one). Used to compare two runs' outputs; a text without provenance is
    returned as it is."""
    if isinstance(text, bytes):
        text = text.decode("utf-8")
    obj = _json(text) if text.lstrip().startswith("{") else None  # None: not JSON, a report
    if obj is None:
        return re.sub(r"\n\n" + re.escape(LINE_PREFIX) + r"[^\n]*\n?\Z", "\n", text)
    if not isinstance(obj, dict) or KEY not in obj:
        return text
    rest = [k for k in obj if k != KEY]
    i = text.rfind(f',\n  "{KEY}": ')
    cut = (text[:i] + "\n}\n") if i >= 0 else ("{}\n" if not rest else None)
    back = None if cut is None else _json(cut)
    if isinstance(back, dict) and list(back) == rest:
        return cut
    obj.pop(KEY)
    return json.dumps(obj, indent=2) + "\n"


def content(path) -> bytes:
    """The bytes of the output file ``path`` without its provenance (:func:`without`) for a
    ``.json`` or ``.md`` file, as they are for any other: what two runs' outputs are compared by."""
    data = Path(path).read_bytes()
    if Path(path).suffix.lower() in (".json", ".md"):
        return without(data).encode("utf-8")
    return data


__all__ = ["content", "provenance", "stamped", "line", "with_line", "json_text", "without", "set_command", "reset_command",
           "command_line", "read_commit", "KEY", "FIELDS", "LINE_PREFIX", "PACKAGES"]
