"""Assemble an engine from component kernels: fill :mod:`.template` in, write it once to a cache
folder, import it, and let numba compile (and cache) it.

Why source generation: numba specialises a function on the *identity* of a jitted function
passed to it as an argument, and such a specialisation cannot be cached, so every process would
pay about a second of compilation per component combination. A generated module that names its
kernels as globals is an ordinary cacheable numba function: the second process loads it from
disk. The module's name is a hash of the kernels' identities and of their modules' source, so
an edited kernel gets a new engine and a stale cache is never used.

The cache folder is ``$KNEELAB_CACHE_DIR`` or ``$XDG_CACHE_HOME/kneelab`` (default
``~/.cache/kneelab``), falling back to the temporary directory if that is not writable.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
from pathlib import Path

from ..errors import ConfigError
from . import template

#: kernels by key, read by the generated modules at import
KERNELS: dict[str, object] = {}
_MODULES: dict[str, object] = {}
_SOURCE_HASH: dict[str, str] = {}


def _file_hash(path: str | None) -> str:
    if path is None:
        return "nofile"
    if path not in _SOURCE_HASH:
        try:
            data = Path(path).read_bytes()
        except OSError:
            data = path.encode()
        _SOURCE_HASH[path] = hashlib.sha256(data).hexdigest()[:16]
    return _SOURCE_HASH[path]


def _package_hash() -> str:
    """One hash of kneelab's own sources (kernels inline helpers from several modules)."""
    key = "<kneelab>"
    if key not in _SOURCE_HASH:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
        _SOURCE_HASH[key] = h.hexdigest()[:16]
    return _SOURCE_HASH[key]


def kernel_key(kernel, what: str) -> str:
    """A stable key for a kernel: module, qualified name and a hash of its module's source."""
    py = getattr(kernel, "py_func", None)
    if py is None or not hasattr(kernel, "signatures"):
        raise ConfigError(
            f"the {what} kernel {kernel!r} is not a numba @njit function; decorate it with @numba.njit "
            "(see docs/architecture.md)"
        )
    mod = py.__module__ or "?"
    if mod.startswith("kneelab.") or mod == "kneelab":
        src = _package_hash()
    else:
        try:
            src = _file_hash(inspect.getsourcefile(py))
        except TypeError:
            src = "nosource"
    return f"{mod}:{py.__qualname__}:{src}"


def cache_dir() -> Path:
    env = os.environ.get("KNEELAB_CACHE_DIR")
    if env:
        base = Path(env)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "kneelab"
    for cand in (base, Path(tempfile.gettempdir()) / f"kneelab-{os.getuid() if hasattr(os, 'getuid') else 'user'}"):
        d = cand / "engines"
        try:
            d.mkdir(parents=True, exist_ok=True)
            probe = d / f".probe-{os.getpid()}"
            probe.write_bytes(b"")
            probe.unlink()
            return d
        except OSError:
            continue
    raise ConfigError(f"no writable cache folder for the compiled engine; set KNEELAB_CACHE_DIR to a writable folder (tried {base})")


def render(ctrl_key: str, ref_key: str, sens_key: str, dist_keys: list[str], key: str) -> str:
    n = len(dist_keys)
    dargs = "".join(f"pd{i}, " for i in range(n))
    dist_globals = "\n".join(f"D{i} = KERNELS[{k!r}]" for i, k in enumerate(dist_keys))
    body = "\n".join(
        f"    a, b = D{i}(pd{i}, t, (x1, x2, v1, v2))\n    f1 += a\n    f2 += b" for i in range(n)
    ) or "    pass"
    return template.SOURCE.format(key=key, ctrl=ctrl_key, ref=ref_key, sens=sens_key, dist_globals=dist_globals,
                                  dargs=dargs, dist_body=body, nacc=template.NACC)


def engine_for(ctrl_kernel, ref_kernel, sens_kernel, dist_kernels):
    """The generated engine module (with ``run`` and ``batch``) for these kernels."""
    keys = [kernel_key(ctrl_kernel, "controller"), kernel_key(ref_kernel, "reference"), kernel_key(sens_kernel, "sensor")]
    dkeys = [kernel_key(k, "disturbance") for k in dist_kernels]
    for k, fn in zip(keys + dkeys, [ctrl_kernel, ref_kernel, sens_kernel, *dist_kernels]):
        KERNELS[k] = fn
    ident = "|".join([template.TEMPLATE_VERSION, *keys, *dkeys])
    digest = hashlib.sha256(ident.encode()).hexdigest()[:20]
    if digest in _MODULES:
        return _MODULES[digest]
    src = render(keys[0], keys[1], keys[2], dkeys, ident)
    d = cache_dir()
    path = d / f"kneelab_engine_{digest}.py"
    if not path.exists() or path.read_text(encoding="utf-8") != src:
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=".py")
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(src)
        os.replace(tmp, path)
    name = f"kneelab_engine_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    _MODULES[digest] = module
    return module
