"""Named scenarios. ``paper("bc")`` / ``paper("abc")`` are the Table III reconstruction.

The paper states neither its desired trajectory, its disturbance, its adaptation gains nor its
duration or solver. These values are a *fit* to Table III (see ``kneelab.paper.fit_table3``
and ``docs/table3.md``), not facts about the paper:

* reference q_d = 0.5 sin(t) rad on both links (the example of the project's issue);
* a constant load torque F = PAPER_DISTURBANCE from t = 0, fitted so that the per-link BC
  reproduces Table III's BC column; the ratio F2/F1 = 0.482 is forced by the BC ratio
  between the links (see docs/table3.md);
* adaptation gains PAPER_GAMMA with the paper's own law (66)/(90), sign corrected, fitted to
  the ABC column;
* 10 s, RK4 at 1 ms, controller at 1 kHz, the paper's per-link form solved exactly.
"""

from __future__ import annotations

import re

import numpy as np

from .controllers import AdaptiveBackstepping, Backstepping, ZeroTorque
from .disturbances import Constant
from .errors import ConfigError
from .model import LegParams, TwoLinkLeg
from .references import Sine
from .scenario import Scenario

BC_GAINS = (9.0, 9.0, 9.0, 9.0)  #: Table II, BC
ABC_GAINS = (11.0, 12.0, 15.0, 20.0)  #: Table II, ABC
# Fitted by kneelab.paper.fit_table3() and rounded to 4 significant digits (tests re-run the fit).
PAPER_DISTURBANCE = (1.212, 0.5843)  #: [N m]
PAPER_GAMMA = (765.1, 989.0)  #: law "paper": dF^/dt = -gamma e2
PAPER_REFERENCE = dict(amplitude=(0.5, 0.5), frequency=(1 / (2 * np.pi), 1 / (2 * np.pi)))


def paper(which: str = "abc", form: str = "per-link", disturbance=PAPER_DISTURBANCE, gamma=PAPER_GAMMA) -> Scenario:
    """The Table III scenario for ``which`` = "bc" or "abc" (or "open-loop": Fig. 3, 10 deg)."""
    leg = TwoLinkLeg(LegParams.paper(), gravity="up")
    if which == "open-loop":
        th = np.deg2rad(10.0)
        return Scenario(model=leg, controller=ZeroTorque(), reference=Sine(amplitude=(0.0, 0.0)),
                        duration=2.0, initial_state=(th, th, 0.0, 0.0), name="paper-open-loop")
    if which == "bc":
        ctrl = Backstepping(BC_GAINS, form=form)
    elif which == "abc":
        ctrl = AdaptiveBackstepping(ABC_GAINS, gamma=gamma, adaptive_law="paper", form=form)
    else:
        raise ConfigError(f"paper scenario {which!r} is unknown; use 'bc', 'abc' or 'open-loop'")
    return Scenario(model=leg, controller=ctrl, reference=Sine(**PAPER_REFERENCE),
                    disturbances=(Constant(disturbance),), duration=10.0, dt=1e-3, control_period=1e-3,
                    torque_limit=100.0, name=f"paper-{which}" + ("" if form == "per-link" else f"-{form}"))


REGISTRY = {
    "paper-bc": lambda: paper("bc"),
    "paper-abc": lambda: paper("abc"),
    "paper-bc-vector": lambda: paper("bc", form="vector"),
    "paper-abc-vector": lambda: paper("abc", form="vector"),
    "paper-open-loop": lambda: paper("open-loop"),
}


#: one line per built-in scenario (``kneelab scenario --list``)
DESCRIPTIONS = {
    "paper-bc": "Table III, BC column: the paper's per-link Backstepping, Table II gains 9/9/9/9",
    "paper-abc": "Table III, ABC column: the paper's per-link Adaptive Backstepping and its adaptive law",
    "paper-bc-vector": "Table III's BC in the vector form (tau = M(q) v + C qd + G, no algebraic loop)",
    "paper-abc-vector": "Table III's ABC in the vector form, the paper's adaptive law",
    "paper-open-loop": "the paper's Fig. 3: no control, both links released at 10 degrees",
}


def get(name: str) -> Scenario:
    if name not in REGISTRY:
        raise ConfigError(f"scenario {name!r} is unknown; use one of {', '.join(map(repr, REGISTRY))}")
    return REGISTRY[name]()


# ----- the examples shipped with the package ------------------------------------------------------------
# The repo's top-level examples/ is their one copy: src/kneelab/examples is a symlink to it, and the wheel
# holds its files as kneelab/examples (pyproject.toml's package-data). Read through importlib.resources.

#: the examples' folders, in the order a bare name (``walk-knee-free``) is looked up in
EXAMPLE_FOLDERS = ("scenarios", "suites", "faults", "tuning", "benchmarks")
EXAMPLE_SUFFIXES = (".toml", ".py")
DESCRIPTION_CHARS = 100  #: a description is cut to this many characters


def examples_root():
    """The examples' folder inside the installed package (an ``importlib.resources`` Traversable)."""
    from importlib.resources import files

    return files("kneelab") / "examples"


def example_files() -> dict:
    """``{key: Traversable}`` of every shipped example, sorted by key: the path below ``examples/``
    without its suffix, e.g. ``"scenarios/walk-knee-free"``, ``"custom_controller"``."""
    out = {}

    def walk(folder, prefix):
        for entry in folder.iterdir():
            if entry.name.startswith((".", "__")):
                continue
            if entry.is_dir():
                walk(entry, f"{prefix}{entry.name}/")
            elif entry.name.endswith(EXAMPLE_SUFFIXES):
                out[prefix + entry.name.rsplit(".", 1)[0]] = entry

    root = examples_root()
    if root.is_dir():
        walk(root, "")
    return dict(sorted(out.items()))


def _cut(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= DESCRIPTION_CHARS else text[: DESCRIPTION_CHARS - 1].rstrip() + "\u2026"


def describe(text: str) -> str:
    """One line about an example file's ``text``: the first sentence of its leading comment (a TOML
    file) or of its docstring (a Python file), else its ``name = "..."``, else ""."""
    lines = text.splitlines()
    comment = []
    for line in lines:
        stripped = line.strip()
        if stripped.startswith("#"):
            comment.append(stripped.lstrip("#").strip())
        elif stripped or comment:
            break
    if not comment:
        m = re.match(r'\s*(?:"""|\'\'\')\s*(.*?)(?:\n\s*\n|"""|\'\'\')', text, flags=re.S)
        if m:
            comment = [m.group(1)]
    if comment:
        joined = " ".join(c for c in comment if c)
        end = re.search(r"\.\s+(?=[A-Z])", joined)  # a sentence's end ("Fig. 3" is not one)
        return _cut(joined if end is None else joined[: end.start() + 1])
    m = re.search(r'^\s*name\s*=\s*"([^"]*)"', text, flags=re.M)
    return _cut(m.group(1)) if m else ""


def listing() -> list[tuple[str, str]]:
    """``[(name, description)]``: the built-in scenarios, then every shipped example (``--list``)."""
    out = [(name, DESCRIPTIONS.get(name, "")) for name in REGISTRY]
    out += [(key, describe(f.read_text(encoding="utf-8"))) for key, f in example_files().items()]
    return out


def lookup(name: str):
    """``("builtin", name)`` for a built-in scenario, else ``("example", key)`` for a shipped example,
    found by its key (``scenarios/walk-knee-free``), its path (``examples/scenarios/walk-knee-free.toml``)
    or its bare name (``walk-knee-free``: the first folder of :data:`EXAMPLE_FOLDERS` that has it).
    An unknown name is one ConfigError sentence naming the close matches."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"scenario name {name!r} is empty or not text; give a name from 'kneelab scenario --list'")
    if name in REGISTRY:
        return "builtin", name
    files = example_files()
    key = name.replace("\\", "/")
    key = key[len("examples/"):] if key.startswith("examples/") else key
    for suffix in EXAMPLE_SUFFIXES:
        if key.endswith(suffix):
            key = key[: -len(suffix)]
            break
    if key in files:
        return "example", key
    if "/" not in key:
        for folder in ("", *(f"{f}/" for f in EXAMPLE_FOLDERS)):
            if folder + key in files:
                return "example", folder + key
    import difflib

    names = [*REGISTRY, *files, *sorted({k.rsplit("/", 1)[-1] for k in files})]
    close = difflib.get_close_matches(key, names, n=3, cutoff=0.6)
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise ConfigError(f"scenario {name!r} is neither a built-in scenario nor a shipped example{hint}; "
                      "'kneelab scenario --list' lists them all")


def example_text(key: str) -> str:
    """The text of the shipped example ``key`` (a key of :func:`example_files`), as the file holds it."""
    files = example_files()
    if key not in files:
        lookup(key)  # the unknown-name sentence, with its close matches
    return files[key].read_text(encoding="utf-8")


def copy_examples(dest) -> list[str]:
    """Copy every shipped example into the new (or empty) folder ``dest``, keeping their layout
    (``dest/scenarios/paper-bc.toml``, ...), so that the README's ``kneelab simulate
    examples/scenarios/paper-bc.toml`` runs after ``kneelab scenario --copy examples``. All or
    nothing: the files are written into a hidden folder beside ``dest``, which one rename makes
    ``dest``. A ``dest`` that holds anything, or is a file, is refused (nothing is overwritten).
    Returns the files' paths below ``dest``."""
    import os
    import shutil
    import tempfile
    from pathlib import Path

    from ._io import OutputError, TMP_PREFIX

    out = Path(dest)
    if out.is_dir() and any(out.iterdir()):
        raise ConfigError(f"{str(out)!r} is not empty; give a new or empty folder to copy the examples into")
    if os.path.lexists(out) and not out.is_dir():
        raise ConfigError(f"{str(out)!r} is a file, not a folder; give a new or empty folder to copy the examples into")
    files = example_files()
    if not files:
        raise ConfigError("this kneelab has no examples installed (its kneelab/examples folder is missing); reinstall it")
    parent = out.parent if str(out.parent) else Path(".")
    made = []
    try:
        p = parent
        while not os.path.lexists(p) and p != p.parent:
            made.append(p)
            p = p.parent
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}examples-", dir=parent))
    except OSError as exc:
        raise OutputError(f"cannot create {str(out)!r}: {exc.strerror or exc}") from None
    names = []
    try:
        try:
            for key, f in files.items():
                rel = key + "." + f.name.rsplit(".", 1)[1]
                target = tmp / rel
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(f.read_bytes())
                names.append(rel)
            umask = os.umask(0)
            os.umask(umask)
            for d in (tmp, *(p for p in tmp.rglob("*") if p.is_dir())):
                os.chmod(d, 0o777 & ~umask)
        except OSError as exc:
            raise OutputError(f"could not copy the examples to {str(out)!r}: {exc.strerror or exc}; nothing was written") from None
        try:
            os.rename(tmp, out)  # onto an empty folder too (POSIX); refused if one appeared meanwhile with files
        except OSError as exc:
            if out.is_dir() and any(out.iterdir()):
                raise ConfigError(f"{str(out)!r} is not empty; give a new or empty folder to copy the examples into") from None
            raise OutputError(f"could not create {str(out)!r}: {exc.strerror or exc}; nothing was written") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for p in made:  # deepest first
            try:
                p.rmdir()
            except OSError:
                break
        raise
    return names


__all__ = ["ABC_GAINS", "BC_GAINS", "DESCRIPTIONS", "PAPER_DISTURBANCE", "PAPER_GAMMA", "REGISTRY", "copy_examples",
           "describe", "example_files", "example_text", "examples_root", "get", "listing", "lookup", "paper"]
