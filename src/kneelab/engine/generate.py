"""The one code generator: a template, a real Python module that ruff and pyflakes read, rendered
into the source of a generated module with a scenario's kernels bound by name. The engine
(:mod:`.codegen`, template :mod:`.loop_template`) and the runtime's tick (:mod:`kneelab.runtime.tick`,
template :mod:`kneelab.runtime.tick_template`) both render through :func:`render`.

What a template may hold besides ordinary code, each replaced by :func:`render`:

* **slots**: a module-level line ``NAME = <placeholder>  # slot ...`` (``NAME`` in capitals). The
  generator replaces the whole line by the lines bound to ``NAME`` (``slots={"KNEE": ["KNEE = True"]}``,
  a kernel's :func:`kernel_binding`, or nothing); every slot must be bound and every binding
  must have its slot.
* **argument lists**: a name in ``args`` (``PD``: one packed vector per disturbance term) followed by
  ``", "`` in a ``def`` or a call is replaced by the names it stands for, each with its ``", "``
  (``pd0, pd1, ``; nothing for none).
* **expressions**: ``NAME(arg)`` for a ``NAME`` in ``exprs`` is replaced by ``exprs[NAME](arg)``
  (``PLANT(pp)``: the packed plant as a tuple of its floats).
* **statements**: a line ``f1, f2 = DIST(t, q1, q2, v1, v2)`` is the summed load of every
  disturbance term (:func:`expand_dist`).
* **shared blocks**: the lines between ``# begin: NAME`` and ``# end: NAME`` must be the same text
  wherever the template repeats a block of that name (the plant's step in ``run`` and
  ``advance``): each copy is real code that the linter checks in its function, and rendering
  fails if two copies differ, so they cannot drift apart.

The rendered text must leave no placeholder name behind (a test and :func:`render` itself check
it). The template's module docstring is replaced by a header naming the template and the key.

Kernels are bound explicitly (:func:`kernel_binding`): a kernel with an importable name (a
module-level function, or a module-level name bound to it) is imported by module and name; one
without (a closure a factory made, a function defined inside another) is looked up in
:data:`KERNELS` by its key with :func:`registered`, which names the key when it is missing. The
generated module reads nothing else of kneelab's state.
"""

from __future__ import annotations

import io
import re
import sys
import textwrap
from pathlib import Path

from ..errors import ConfigError

#: kernels without an importable name, by key (:func:`kernel_binding`), read with :func:`registered`
KERNELS: dict[str, object] = {}

_SLOT = re.compile(r"^([A-Z][A-Z0-9_]*)(?:: [^=]+)? = .*  # slot\b.*$")
_BEGIN = re.compile(r"^\s*# begin: (\w+)$")
_END = re.compile(r"^\s*# end: (\w+)$")
_DIST_LINE = re.compile(r"^(\s*)(\w+), (\w+) = DIST\((.*)\)$")
_NJIT_LINE = re.compile(r"^@njit\(.*\)$", re.M)


def registered(key: str):
    """The kernel registered under ``key`` (:data:`KERNELS`): what a generated module calls for a
    kernel that has no importable name. A missing key is a ConfigError naming it."""
    try:
        return KERNELS[key]
    except KeyError:
        raise ConfigError(
            f"the generated module needs the kernel {key!r}, which this process has not registered (it has no importable "
            "name); build the module through kneelab.engine (simulate, engine_module) or kneelab.runtime, which register it"
        ) from None


def python_function(kernel):
    """The Python function of a kernel: an ``@njit`` function's ``py_func``, or the kernel itself
    (a plain function: what ``@njit`` returns under ``NUMBA_DISABLE_JIT=1``)."""
    return getattr(kernel, "py_func", kernel)


_INLINED: dict[int, tuple] = {}


def inline_copy(kernel):
    """``kernel`` re-jitted with ``inline="always"``: numba then compiles it as part of the loop
    that calls it, under the loop's options. Not cached on its own (it would share the kernel's
    cache file): it lives on in the compiled, cached ``run``. One copy per kernel object."""
    from numba import njit

    hit = _INLINED.get(id(kernel))
    if hit is None or hit[0] is not kernel:
        hit = (kernel, njit(error_model="numpy", inline="always")(kernel.py_func))
        _INLINED[id(kernel)] = hit
    return hit[1]


def importable_name(kernel) -> tuple[str, str] | None:
    """``(module, name)`` from which ``from module import name`` gives this very kernel object, or None:
    its qualified name in its module if that is the kernel, else the first (sorted) module-level name
    bound to it; never for ``__main__`` or a generated module (``kneelab_*``)."""
    py = getattr(kernel, "py_func", kernel)
    modname = getattr(py, "__module__", None)
    if not modname or modname == "__main__" or modname.startswith("kneelab_"):
        return None
    mod = sys.modules.get(modname)
    if mod is None:
        return None
    qual = getattr(py, "__qualname__", "")
    if qual.isidentifier() and getattr(mod, qual, None) is kernel:
        return modname, qual
    names = sorted(n for n, v in vars(mod).items() if v is kernel and n.isidentifier())
    return (modname, names[0]) if names else None


def kernel_binding(slot: str, kernel, key: str, wrap: str | None = None) -> list[str]:
    """The generated lines that bind the template's slot ``slot`` to ``kernel``: imported by module
    and name (:func:`importable_name`), else registered under ``key`` (:data:`KERNELS`) and looked up
    with :func:`registered`. ``wrap``: ``"inline"`` binds :func:`inline_copy` of it, ``"python"`` its
    Python function (:func:`python_function`). Always two lines, whatever the wrap, so that the
    Python engine's lines are the compiled engine's, line for line; the template imports
    ``registered``, ``inline_copy`` and ``python_function`` from this module.
    ``kernel=None``: looked up by ``key`` alone (registered by whoever imports the module)."""
    local = f"_{slot}_kernel"
    ref = None if kernel is None else importable_name(kernel)
    if ref is not None:
        line = f"from {ref[0]} import {ref[1]} as {local}"
    else:
        if kernel is not None:
            KERNELS[key] = kernel
        line = f"{local} = registered({key!r})  # no importable name (a closure or a local function)"
    if wrap not in _WRAPS:
        raise ValueError(f"wrap = {wrap!r}; use None, 'inline' or 'python'")
    return [line, f"{slot} = {_WRAPS[wrap].format(local)}"]


#: how :func:`kernel_binding` wraps a kernel (the template imports these helpers from this module)
_WRAPS = {None: "{}", "inline": "inline_copy({})", "python": "python_function({})"}


def template_path(module: str) -> Path:
    """The file of a template module (``kneelab.engine.loop_template``), found without importing it."""
    parts = module.split(".")
    if parts[0] != "kneelab":
        raise ValueError(f"template {module!r} is not a kneelab module")
    return Path(__file__).resolve().parents[1].joinpath(*parts[1:]).with_suffix(".py")


_TEXT: dict[str, tuple[float, str]] = {}


def template_text(module: str | Path) -> str:
    """The text of a template: a kneelab module by name (:func:`template_path`) or a file, read once
    per change of its file."""
    path = Path(module) if isinstance(module, Path) else template_path(module)
    stamp = path.stat().st_mtime_ns
    hit = _TEXT.get(str(path))
    if hit is None or hit[0] != stamp:
        hit = (stamp, path.read_text(encoding="utf-8"))
        _TEXT[str(path)] = hit
    return hit[1]


def expand_dist(line: str, n: int) -> str:
    """A template line ``f1, f2 = DIST(t, q1, q2, v1, v2)`` as one call per disturbance term, summed
    in order from 0.0 (the arguments evaluated once, before the first term); other lines as they are.
    Why not one helper taking every term: with many terms it would need more than the 30 positional
    arguments above which CPython passes them as ``*args``, which numba cannot inline."""
    m = _DIST_LINE.match(line)
    if m is None:
        return line
    ind, o1, o2, args = m.groups()
    parts = [a.strip() for a in args.split(",")]
    if len(parts) != 5:
        raise ValueError(f"template: DIST takes (t, q1, q2, v1, v2): {line.strip()!r}")
    out = [f"{ind}{o1} = 0.0", f"{ind}{o2} = 0.0"]
    if n:
        out.append(f"{ind}dist_t = {parts[0]}")
        out.append(f"{ind}dist_x = ({', '.join(parts[1:])})")
    for i in range(n):
        out.append(f"{ind}dist_a, dist_b = D{i}(pd{i}, dist_t, dist_x)")
        out.append(f"{ind}{o1} += dist_a")
        out.append(f"{ind}{o2} += dist_b")
    return "\n".join(out)


def check_blocks(text: str, where: str = "template") -> dict[str, str]:
    """The shared blocks of a template (``# begin: NAME`` ... ``# end: NAME``), by name, after
    checking that every copy of a block is the same text (dedented); a ValueError otherwise."""
    blocks: dict[str, str] = {}
    open_name, start = None, 0
    lines = text.split("\n")
    for i, line in enumerate(lines):
        b, e = _BEGIN.match(line), _END.match(line)
        if b:
            if open_name is not None:
                raise ValueError(f"{where}: block {b.group(1)!r} begins inside block {open_name!r} (line {i + 1})")
            open_name, start = b.group(1), i + 1
        elif e:
            if e.group(1) != open_name:
                raise ValueError(f"{where}: '# end: {e.group(1)}' at line {i + 1} closes no open block of that name")
            body = textwrap.dedent("\n".join(lines[start:i]))
            if open_name in blocks and blocks[open_name] != body:
                raise ValueError(f"{where}: the copies of block {open_name!r} differ (the one ending at line {i + 1}); "
                                 "make them the same text")
            blocks[open_name] = body
            open_name = None
    if open_name is not None:
        raise ValueError(f"{where}: block {open_name!r} is not closed")
    return blocks


def placeholders(text: str, names) -> list[str]:
    """The names of ``names`` that occur in ``text`` as code (not in comments or strings). A quick
    search first: only text that holds one of them at all is tokenized (tokenizing an engine
    costs about 60 ms, a first simulate()'s start-up)."""
    names = set(names)
    if not names or re.search(r"\b(?:" + "|".join(map(re.escape, sorted(names))) + r")\b", text) is None:
        return []
    import tokenize

    found = []
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.NAME and tok.string in names and tok.string not in found:
            found.append(tok.string)
    return found


_CHECKED: dict[str, tuple | None] = {}


def _checked(text: str, where: str):
    """A template's shared blocks checked (:func:`check_blocks`), once per text: the lines
    ``[start, stop)`` of its module docstring, or None."""
    if text not in _CHECKED:
        check_blocks(text, where)
        span = None
        if text.startswith('"""'):  # the module docstring (the tests compile every template)
            span = (0, text.count("\n", 0, text.index('"""', 3)) + 1)
        if len(_CHECKED) > 16:
            _CHECKED.clear()
        _CHECKED[text] = span
    return _CHECKED[text]


def render(module: str | Path, header: str, *, slots: dict[str, list[str]], args: dict[str, list[str]] | None = None,
           exprs: dict | None = None, n_dist: int = 0, python: bool = False) -> str:
    """The source of a generated module from the template ``module`` (module doc): its docstring
    replaced by ``header``, each slot by its lines, each argument list and expression placeholder
    expanded, each ``DIST`` line written out for ``n_dist`` terms, the shared blocks checked. With
    ``python``, every ``@njit`` line is a comment (nothing compiled, the lines unchanged)."""
    args = args or {}
    exprs = exprs or {}
    text = template_text(module)
    doc = _checked(text, str(module))
    lines = text.split("\n")
    if doc is not None:
        lines[doc[0]:doc[1]] = ['"""' + header.replace('"""', "'''") + '"""']
    out, seen = [], set()
    for line in lines:
        m = _SLOT.match(line)
        if m is None:
            out.append(line)
            continue
        name = m.group(1)
        if name not in slots:
            raise ValueError(f"{module}: slot {name} is not bound; give render(slots={{{name!r}: [...]}})")
        seen.add(name)
        out.extend(slots[name])
    extra = set(slots) - seen
    if extra:
        raise ValueError(f"{module}: no slot for {', '.join(sorted(extra))}; mark its line '{sorted(extra)[0]} = ...  # slot'")
    src = "\n".join(out)
    for name, items in args.items():
        src = re.sub(rf"\b{name}, ", "".join(f"{x}, " for x in items), src)
    for name, fn in exprs.items():
        src = re.sub(rf"\b{name}\((\w+)\)", lambda m, fn=fn: fn(m.group(1)), src)
    src = "\n".join(expand_dist(line, n_dist) for line in src.split("\n"))
    # what must be gone: the expanded names, and each slot bound to no line (DIST: its lines are expanded)
    left = placeholders(src, [*args, *exprs, "DIST", *(n for n, v in slots.items() if not v)])
    if left:
        raise ValueError(f"{module}: placeholder {', '.join(left)} left in the generated source; the template "
                         "uses it where render does not replace it")
    if python:
        src = _NJIT_LINE.sub(lambda m: f"# {m.group(0)}: not compiled (engine=\"python\")", src)
    return src
