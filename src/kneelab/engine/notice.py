"""Saying that an engine is being compiled: the first run of a scenario compiles its engine (seconds
to minutes), later runs load it from numba's cache in the cache folder
(:func:`kneelab.engine.codegen.cache_dir`) and say nothing.

How it knows: numba announces every real compilation with its ``"numba:compile"`` event, after it
has looked in its cache and found nothing (``Dispatcher.compile``: a cache hit returns before the
event). :func:`install` registers one listener for that event; it speaks for the functions of
kneelab's generated modules (``kneelab_engine_<digest>``, the simulation loop, and
``kneelab_tick_<digest>``, the supervised tick) and, apart, for kneelab's own numba functions
compiled outside an engine (the CSV writer, the supervised run's helpers: numba caches those
itself, beside the package or in ``NUMBA_CACHE_DIR``, once for an installation), and only for the
outermost compilation while several nest (``batch`` compiling ``run``, an engine compiling its
kernels). That is numba's own notion of "not in the cache", so a load from the cache never speaks,
however slow the disk; a timer that speaks after a second would have called a slow load a
compilation and kept quiet about a short compile. (Numba's cache index files could be read too,
but their key holds numba's internal types and the CPU's name.)

What it says, through :mod:`logging` (logger ``"kneelab"``):

- INFO, once per process (and once per command of the CLI): ``compiling the engine for this
  scenario (once; cached in <folder>)``, when the first engine compilation starts; and
  ``compiling kneelab's numba helpers (once per installation; cached in <numba's folder>)`` for
  the first compilation of the helpers (a new installation, or a new ``NUMBA_CACHE_DIR``);
- DEBUG, for each compilation: which function started, and when it ended, how long it took.

A library user sees nothing unless logging shows the ``kneelab`` logger's INFO records
(``logging.basicConfig(level=logging.INFO)``). The command line (:func:`cli_start`) shows them on
stderr as ``kneelab: compiling ...``; on a terminal a spinner with the seconds so far runs on the
line below while a compilation lasts, and is erased when it ends (nothing of it is left in a log
file or a pipe). :data:`COMPILED` keeps every compilation of this process (``kneelab warmup``
reads it).
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time

LOGGER = logging.getLogger("kneelab")
#: the start of the INFO line (the CLI prints it after "kneelab: "); tests that count stderr lines
#: leave out the lines that start with "kneelab: " + this
MESSAGE_START = "compiling the engine for this scenario"
#: the INFO line of the first compilation of kneelab's own numba functions outside an engine (the CSV
#: writer, the supervised run's helpers: cached by numba itself, once for an installation)
HELPERS_START = "compiling kneelab's numba helpers"
PREFIXES = ("kneelab_engine_", "kneelab_tick_")  #: the generated modules whose compilation is announced

COMPILED: list = []  #: (module name, function name, seconds) of every announced compilation of this process

_lock = threading.Lock()
_state = {"installed": False, "depth": 0, "announced": False, "announced_helpers": False, "t0": 0.0, "spinner": None,
          "folder": None}


def _cache_folder() -> str:
    folder = _state.get("folder")
    try:
        return str(folder()) if folder is not None else "the kneelab cache folder"
    except Exception:  # noqa: BLE001 - the message must not fail a compilation
        return "the kneelab cache folder"


def _ours(event) -> tuple[str, str, str, object] | None:
    """(module, function, "engine" or "helper", dispatcher) for a compilation of kneelab's, else None."""
    data = event.data or {}
    disp = data.get("dispatcher")
    fn = getattr(disp, "py_func", None)
    mod = getattr(fn, "__module__", "") or ""
    if mod.startswith(PREFIXES):
        return mod, getattr(fn, "__name__", "?"), "engine", disp
    if mod == "kneelab" or mod.startswith("kneelab."):
        return mod, getattr(fn, "__name__", "?"), "helper", disp
    return None


def _numba_cache(disp) -> str:
    """Where numba caches a helper: beside the package, or NUMBA_CACHE_DIR, or its user-wide folder."""
    try:
        from numba.core import config

        if getattr(config, "CACHE_DIR", ""):  # NUMBA_CACHE_DIR: its root, not one module's folder in it
            return str(config.CACHE_DIR)
        path = getattr(getattr(disp, "_cache", None), "cache_path", None)
        return str(path) if path else "numba's cache"
    except Exception:  # noqa: BLE001 - the message must not fail a compilation
        return "numba's cache"


class _Callbacks:
    """What the listener does (:func:`install` wraps it in numba's ``Listener``, so that importing
    this module does not import numba). Nothing here may raise into numba's compiler."""

    def on_start(self, event):
        with contextlib.suppress(Exception):
            self._start(event)

    def on_end(self, event):
        with contextlib.suppress(Exception):
            self._end(event)

    def _start(self, event):
        who = _ours(event)
        if who is None:
            return
        kind = who[2]
        with _lock:
            _state["depth"] += 1
            if _state["depth"] != 1:
                return
            _state["t0"] = time.perf_counter()
            key = "announced" if kind == "engine" else "announced_helpers"
            first = not _state[key]
            _state[key] = True
        if first and kind == "engine":
            LOGGER.info("%s (once; cached in %s)", MESSAGE_START, _cache_folder())
        elif first:
            LOGGER.info("%s (once per installation; cached in %s)", HELPERS_START, _numba_cache(who[3]))
        LOGGER.debug("compiling %s.%s", who[0], who[1])
        sp = _state["spinner"]
        if sp is not None:
            sp.start()

    def _end(self, event):
        who = _ours(event)
        if who is None:
            return
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] != 0:
                return
            took = time.perf_counter() - _state["t0"]
        sp = _state["spinner"]
        if sp is not None:
            sp.stop()
        COMPILED.append((who[0], who[1], took))
        LOGGER.debug("compiled %s.%s in %.1f s", who[0], who[1], took)


_CALLBACKS = _Callbacks()


def install(folder=None) -> None:
    """Listen to numba's compilations (once per process; :func:`codegen.compile_under_lock` and the
    CLI call it). ``folder``: the function giving the cache folder the message names
    (:func:`kneelab.engine.codegen.cache_dir`, passed in so that this module imports nothing of kneelab)."""
    if folder is not None:
        _state["folder"] = folder
    if _state["installed"]:
        return
    try:
        from numba.core import event
    except ImportError:  # no numba: nothing compiles
        return

    class Listener(event.Listener):
        def on_start(self, ev):
            _CALLBACKS.on_start(ev)

        def on_end(self, ev):
            _CALLBACKS.on_end(ev)

    with _lock:
        if not _state["installed"]:
            event.register("numba:compile", Listener())
            _state["installed"] = True


class Spinner:
    """A transient line on a terminal while a compilation lasts: ``  | 12 s``, erased at the end."""

    FRAMES = "|/-\\"

    def __init__(self, stream_getter, period: float = 0.2):
        self._get = stream_getter
        self._period = period
        self._stop = threading.Event()
        self._thread = None

    def start(self):
        self._stop.clear()
        self._thread = threading.Thread(target=self._spin, name="kneelab-compile-spinner", daemon=True)
        self._thread.start()

    def _spin(self):
        t0 = time.perf_counter()
        i = 0
        while not self._stop.wait(self._period if i else 0.0):
            with contextlib.suppress(Exception):
                s = self._get()
                s.write(f"\r  {self.FRAMES[i % len(self.FRAMES)]} compiling, {time.perf_counter() - t0:.0f} s")
                s.flush()
            i += 1
        with contextlib.suppress(Exception):
            s = self._get()
            s.write("\r\033[K")
            s.flush()

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None


class _StderrHandler(logging.Handler):
    """``kneelab: <message>`` on the current ``sys.stderr`` (looked up at each record, so that a
    redirected stderr is followed); on a terminal the line is cleared first (a progress bar may be
    drawn on it)."""

    def emit(self, record):
        try:
            s = sys.stderr
            if s is None:
                return
            clear = "\r\033[K" if s.isatty() else ""  # on a terminal, not after a progress bar's text
            s.write(f"{clear}kneelab: {record.getMessage()}\n")
            s.flush()
        except (OSError, ValueError):  # a closed or broken stderr must not stop the command
            return


def cli_start(folder=None):
    """For the command line: show the ``kneelab`` logger's INFO records on stderr, with a spinner on
    a terminal, and announce this command's first compilation (``folder``: as for :func:`install`).
    Returns what :func:`cli_end` takes."""
    install(folder)
    handler = _StderrHandler(level=logging.INFO)
    old_level = LOGGER.level
    LOGGER.addHandler(handler)
    if LOGGER.getEffectiveLevel() > logging.INFO:
        LOGGER.setLevel(logging.INFO)
    tty = False
    with contextlib.suppress(Exception):
        tty = bool(sys.stderr is not None and sys.stderr.isatty())
    old = {k: _state[k] for k in ("spinner", "announced", "announced_helpers")}
    _state["spinner"] = Spinner(lambda: sys.stderr) if tty else None
    _state["announced"] = _state["announced_helpers"] = False
    return handler, old_level, old


def cli_end(token) -> None:
    handler, old_level, old = token
    LOGGER.removeHandler(handler)
    LOGGER.setLevel(old_level)
    _state["spinner"] = old["spinner"]
    for k in ("announced", "announced_helpers"):
        _state[k] = old[k] or _state[k]


def is_compile_line(line: str) -> bool:
    """Whether a line of the CLI's stderr is a compile notice, the engine's or the helpers' (for
    tests that count lines)."""
    return (line.startswith("kneelab: " + MESSAGE_START + " (once; cached in ")
            or line.startswith("kneelab: " + HELPERS_START + " (once per installation; cached in "))


def strip_notice(text: str) -> str:
    """The CLI's stderr ``text`` without its compile notice lines (:func:`is_compile_line`): what a
    test that counts stderr lines compares, the same on a cold cache and a warm one."""
    return "".join(ln for ln in str(text).splitlines(keepends=True) if not is_compile_line(ln))


__all__ = ["install", "cli_start", "cli_end", "is_compile_line", "strip_notice", "COMPILED", "MESSAGE_START", "HELPERS_START",
           "LOGGER"]
