"""Saying that an engine is being compiled: the first run of a scenario compiles its engine (seconds
to minutes), later runs load it from numba's cache in the cache folder
(:func:`kneelab.engine.codegen.cache_dir`) and say nothing.

How it knows: numba announces every real compilation with its ``"numba:compile"`` event, after it
has looked in its cache and found nothing (``Dispatcher.compile``: a cache hit returns before the
event). :func:`install` registers one listener for that event; it speaks only for the functions
of kneelab's generated modules (``kneelab_engine_<digest>``, the simulation loop, and
``kneelab_tick_<digest>``, the supervised tick), and only for the outermost one while several nest
(``batch`` compiling ``run``). That is numba's own notion of "not in the cache", so a load from
the cache never speaks, however slow the disk; a timer that speaks after a second would have
called a slow load a compilation and kept quiet about a short compile. (Numba's cache index
files could be read too, but their key holds numba's internal types and the CPU's name.)

What it says, through :mod:`logging` (logger ``"kneelab"``):

- INFO, once per process (and once per command of the CLI): ``compiling the engine for this
  scenario (once; cached in <folder>)``, when the first compilation starts;
- DEBUG, for each compilation: which module started, and when it ended, how long it took.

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
PREFIXES = ("kneelab_engine_", "kneelab_tick_")  #: the generated modules whose compilation is announced

COMPILED: list = []  #: (module name, function name, seconds) of every announced compilation of this process

_lock = threading.Lock()
_state = {"installed": False, "depth": 0, "announced": False, "t0": 0.0, "spinner": None, "folder": None}


def _cache_folder() -> str:
    folder = _state.get("folder")
    try:
        return str(folder()) if folder is not None else "the kneelab cache folder"
    except Exception:  # noqa: BLE001 - the message must not fail a compilation
        return "the kneelab cache folder"


def _ours(event) -> tuple[str, str] | None:
    data = event.data or {}
    disp = data.get("dispatcher")
    fn = getattr(disp, "py_func", None)
    mod = getattr(fn, "__module__", "") or ""
    if mod.startswith(PREFIXES):
        return mod, getattr(fn, "__name__", "?")
    return None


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
        with _lock:
            _state["depth"] += 1
            if _state["depth"] != 1:
                return
            _state["t0"] = time.perf_counter()
            first = not _state["announced"]
            _state["announced"] = True
        if first:
            LOGGER.info("%s (once; cached in %s)", MESSAGE_START, _cache_folder())
        LOGGER.debug("compiling %s.%s", *who)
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
        except Exception:  # noqa: BLE001 - a closed terminal must not stop the command
            pass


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
    old_spinner, old_announced = _state["spinner"], _state["announced"]
    _state["spinner"] = Spinner(lambda: sys.stderr) if tty else None
    _state["announced"] = False
    return handler, old_level, old_spinner, old_announced


def cli_end(token) -> None:
    handler, old_level, old_spinner, old_announced = token
    LOGGER.removeHandler(handler)
    LOGGER.setLevel(old_level)
    _state["spinner"] = old_spinner
    _state["announced"] = old_announced or _state["announced"]


def is_compile_line(line: str) -> bool:
    """Whether a line of the CLI's stderr is the compile notice (for tests that count lines)."""
    return line.startswith("kneelab: " + MESSAGE_START + " (once; cached in ")


def strip_notice(text: str) -> str:
    """The CLI's stderr ``text`` without its compile notice lines (:func:`is_compile_line`): what a
    test that counts stderr lines compares, the same on a cold cache and a warm one."""
    return "".join(ln for ln in str(text).splitlines(keepends=True) if not is_compile_line(ln))


__all__ = ["install", "cli_start", "cli_end", "is_compile_line", "strip_notice", "COMPILED", "MESSAGE_START", "LOGGER"]
