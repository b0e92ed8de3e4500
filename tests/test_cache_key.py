"""The compiled engine's cache key hashes what the kernels and the loop can reach, and nothing else
(engine/codegen.py: reach_hash, loop_hash): an edited helper gets a new engine (never a stale cache),
an edit elsewhere recompiles nothing."""

import importlib
import sys
import textwrap
from pathlib import Path

import pytest
from numba import njit

import kneelab
from kneelab.engine import codegen

HELPER = """
from numba import njit

@njit(cache=False)
def gain():
    return {value}
"""
KERNEL = """
from numba import njit
import reachpkg_helper

@njit(cache=False)
def kernel(p, t):
    return reachpkg_helper.gain() * t
"""
OTHER = '"""{text}"""\n'


@pytest.fixture
def package(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))

    def write(name, text):
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(text), encoding="utf-8")

    def key():
        codegen._SOURCE_HASH.clear()
        codegen._KEYS.clear()
        for name in ("reachpkg_helper", "reachpkg_kernel"):
            sys.modules.pop(name, None)
        mod = importlib.import_module("reachpkg_kernel")
        return codegen.kernel_key(mod.kernel, "reference")

    write("reachpkg_helper", HELPER.format(value=1.0))
    write("reachpkg_kernel", KERNEL)
    write("reachpkg_other", OTHER.format(text="one"))
    yield write, key
    for name in ("reachpkg_helper", "reachpkg_kernel", "reachpkg_other"):
        sys.modules.pop(name, None)
    codegen._SOURCE_HASH.clear()
    codegen._KEYS.clear()


def test_an_edited_helper_changes_the_key_and_an_unrelated_file_does_not(package):
    write, key = package
    k1 = key()
    write("reachpkg_other", OTHER.format(text="two"))
    assert key() == k1
    write("reachpkg_helper", HELPER.format(value=2.0))
    assert key() != k1


def _controller_kernel(name):
    c = kneelab.scenarios.paper(name).controller
    k = type(c).kernel
    return k if hasattr(k, "py_func") else c.kernel


def test_a_kneelab_kernel_reaches_its_helpers_and_not_the_cli():
    files = {}
    codegen._reach_value(_controller_kernel("abc"), files, set(), 0)
    root = Path(kneelab.__file__).resolve().parent  # the package, installed or in a checkout
    names = {Path(p).resolve().relative_to(root).as_posix() for p in files}
    assert "controllers/backstepping.py" in names
    assert "model/_kernels.py" in names  # the plant's terms, compiled into the controller
    assert not names & {"cli.py", "compare.py", "report/__init__.py", "scenario.py", "schema.py"}


def test_the_loop_hash_follows_the_plant_kernels_and_not_the_reports():
    from kneelab import compare
    from kneelab.model import _kernels

    codegen._SOURCE_HASH.clear()
    base = codegen.loop_hash()
    codegen._SOURCE_HASH.clear()
    codegen._SOURCE_HASH[compare.__file__] = "edited"
    assert codegen.loop_hash() == base
    codegen._SOURCE_HASH.clear()
    codegen._SOURCE_HASH[_kernels.__file__] = "edited"
    assert codegen.loop_hash() != base
    # the generated loop names the layout's indices and numba compiles their values in: a reordered
    # accumulator must not load an engine compiled with the old offsets
    from kneelab import layout

    codegen._SOURCE_HASH.clear()
    codegen._SOURCE_HASH[layout.__file__] = "edited"
    assert codegen.loop_hash() != base
    codegen._SOURCE_HASH.clear()


def test_the_loop_hash_follows_the_templates_text_and_the_generator():
    """The template module is read, never imported: its text (and the generator's) must be in the key."""
    from kneelab.engine import generate, template

    codegen._SOURCE_HASH.clear()
    base = codegen.loop_hash()
    for path in (str(template.PATH), generate.__file__, codegen.__file__):
        codegen._SOURCE_HASH.clear()
        codegen._SOURCE_HASH[path] = "edited"
        assert codegen.loop_hash() != base, path
    codegen._SOURCE_HASH.clear()


def test_a_tick_modules_name_changes_with_its_template():
    from kneelab.engine import generate
    from kneelab.runtime import tick

    sc = kneelab.scenarios.paper("bc")
    args = (type(sc.controller).kernel, type(sc.reference).kernel, False)
    codegen._SOURCE_HASH.clear()
    d1 = tick.ident(*args)[1]
    codegen._SOURCE_HASH.clear()
    codegen._SOURCE_HASH[str(generate.template_path(tick.TEMPLATE))] = "edited"
    assert tick.ident(*args)[1] != d1
    codegen._SOURCE_HASH.clear()
    assert tick.ident(*args)[1] == d1


def test_an_engines_name_changes_with_the_loop_hash(monkeypatch):
    ctrl = _controller_kernel("bc")
    args = (ctrl, ctrl, ctrl, [])  # any kernels: only the identity's dependence on the loop is tested
    codegen._SOURCE_HASH.clear()
    codegen._KEYS.clear()
    d1 = codegen._ident(*args, False, False, "safe")[-1]
    monkeypatch.setattr(codegen, "loop_hash", lambda: "another loop")
    assert codegen._ident(*args, False, False, "safe")[-1] != d1


def test_the_compile_lock_makes_a_second_compiler_wait(tmp_path, monkeypatch):
    """Two compilers of one engine: the second waits for the first's lock (then finds the engine in
    numba's cache) instead of compiling it too."""
    import threading

    monkeypatch.setenv("KNEELAB_CACHE_DIR", str(tmp_path))
    order, held = [], threading.Event()

    def first():
        with codegen.compile_lock("kneelab_engine_test"):
            held.set()
            order.append("first in")
            threading.Event().wait(0.3)
            order.append("first out")

    def second():
        held.wait()
        with codegen.compile_lock("kneelab_engine_test"):
            order.append("second in")

    a, b = threading.Thread(target=first), threading.Thread(target=second)
    a.start(), b.start()
    a.join(10), b.join(10)
    assert order == ["first in", "first out", "second in"]
    assert (tmp_path / "engines" / "kneelab_engine_test.lock").exists()


@njit
def _lock_test_load(p, t, x):  # a disturbance kernel of this test alone: its engine is new to the process
    return p[0], 0.0


def test_simulate_and_a_batch_compile_under_the_engines_lock(monkeypatch):
    """The run and batch overloads are compiled (or loaded) under the lock named after the engine's
    module, once per process: a second simulate() takes no lock."""
    import contextlib
    from dataclasses import dataclass

    import numpy as np

    from kneelab.disturbances import Disturbance
    from kneelab.schema import Vector, param

    cls = dataclass(frozen=True, eq=False)(type("LockTestLoad", (Disturbance,), {
        "__annotations__": {"value": np.ndarray}, "value": param(0.5, Vector(), "load")}))
    kneelab.register("disturbance", "test-lock-load")(cls)
    cls.kernel = _lock_test_load
    names = []
    real = codegen.compile_lock

    @contextlib.contextmanager
    def spy(name):
        names.append(name)
        with real(name):
            yield

    monkeypatch.setattr(codegen, "compile_lock", spy)
    sc = kneelab.scenarios.paper("bc").replace(duration=0.05, disturbances=(cls(),))
    kneelab.simulate(sc)
    kneelab.simulate_batch(sc, seeds=[1, 2])
    mod = kneelab.engine.engine_module(sc)
    assert len(names) == 2 and set(names) == {mod.__name__}  # run (one overload for both), batch
    kneelab.simulate(sc.replace(duration=0.1))
    kneelab.simulate_batch(sc.replace(duration=0.1), seeds=[3])
    assert len(names) == 2
