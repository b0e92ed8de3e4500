"""The kernel contract that needs the compiler: a component's kernel compiled for its kind's
declared argument types (:data:`kneelab.schema.KERNEL_SIGNATURES`), and numba's typing errors turned
into one sentence naming the component. Below the engine (which calls :func:`engine_error`) and
:mod:`kneelab.check` (which calls :func:`compile_kernel`)."""

from __future__ import annotations

from .errors import ConfigError
from .schema import KERNEL_SIGNATURES, check_kernel, kernel_of, numba_first_line, typing_error
from .text import class_label


def own_kernel(kernel) -> bool:
    """Whether ``kernel`` is kneelab's own (it and everything it calls are kneelab's)."""
    mod = getattr(getattr(kernel, "py_func", None), "__module__", None) or ""
    return mod == "kneelab" or mod.startswith("kneelab.")


def compile_kernel(cls) -> str:
    """Compile the kernel of the component class ``cls`` for its kind's argument types, as the
    engine passes them (:data:`kneelab.schema.KERNEL_SIGNATURES`), and check that it returns a
    tuple of as many float64s as the kind's kernel returns. Returns numba's return type as text;
    a kernel that numba cannot type, or that returns something else, is a :class:`ConfigError`
    naming the class and the fix."""
    from numba import types as nt

    sig = KERNEL_SIGNATURES[cls.kind]
    name = class_label(cls)
    kernel = kernel_of(cls)
    check_kernel(cls, kernel, sig.kind)
    argtypes = sig.numba_types()
    try:
        kernel.compile(argtypes)
    except Exception as exc:  # numba's error, in one sentence
        err = typing_error(cls, exc)
        if err is None:
            err = ConfigError(f"the kernel of {name} does not compile for {sig.types_text()}: {type(exc).__name__}: "
                              f"{numba_first_line(exc)}; fix the kernel (docs/architecture.md, Kernel signatures)")
        raise err from None
    rt = kernel.overloads[argtypes].signature.return_type
    n = len(sig.returns)
    items = list(rt.types) if isinstance(rt, nt.BaseTuple) else None
    if items is None or len(items) != n:
        got = f"{len(items)} values" if items is not None else f"a {rt}, not a tuple"
        raise ConfigError(f"the kernel of {name} returns {got} ({rt}); a {sig.kind} kernel returns the tuple "
                          f"({', '.join(sig.returns)}): return {n} floats")
    bad = [i for i, t in enumerate(items) if nt.unliteral(t) != nt.float64]
    if bad:
        i = bad[0]
        hint = " (write 0.0, not 0)" if isinstance(nt.unliteral(items[i]), nt.Integer) else ""
        raise ConfigError(f"the kernel of {name} returns {sig.returns[i]} as {items[i]}, not float64; "
                          f"return {n} floats{hint}")
    return str(rt)


def engine_error(sc, exc):
    """The :class:`ConfigError` to raise instead of ``exc``, a numba typing error met while the engine
    of scenario ``sc`` compiled: the first of its components whose kernel does not compile alone
    (:func:`compile_kernel`: one sentence naming it), else one naming them all. ``None`` for any
    other exception (the caller re-raises it)."""
    try:
        from numba.core.errors import TypingError
    except ImportError:  # pragma: no cover
        return None
    if not isinstance(exc, TypingError):
        return None
    comps = (sc.controller, sc.reference, sc.sensors, *sc.disturbances)
    for c in comps:
        cls = type(c)
        if cls.kind not in KERNEL_SIGNATURES or own_kernel(cls.kernel):
            continue  # kneelab's own kernels are tested
        try:
            compile_kernel(cls)
        except ConfigError as err:
            return err
    names = ", ".join(sorted({class_label(type(c)) for c in comps if not own_kernel(type(c).kernel)})) or "kneelab's own"
    return ConfigError(f"the engine of {sc.name!r} does not compile with the kernels of {names}: {numba_first_line(exc)}; "
                       "run kneelab.check_component on each of your components")


def exception_text(exc, limit: int = 160) -> str:
    """An exception as one line for a message: ``Type: its text``, whitespace folded, cut to ``limit``."""
    text = " ".join(str(exc).split())
    if not text:
        return type(exc).__name__
    return f"{type(exc).__name__}: {text[:limit - 3] + '...' if len(text) > limit else text}"


class KernelRaised(ConfigError):
    """A component's kernel raised during a compiled run (``said``: the exception, as one line)."""

    def __init__(self, message: str, said: str):
        super().__init__(message)
        self.said = said


def kernel_raised(sc, exc):
    """The :class:`ConfigError` to raise instead of ``exc``, an exception that a component's kernel
    raised in the middle of a compiled run of scenario ``sc`` (a parallel batch hands it on as a
    ``SystemError`` whose cause is the kernel's exception): one line naming the exception and the
    components whose kernels are the user's, and how to step into them."""
    cause = exc
    if isinstance(exc, SystemError) and (exc.__cause__ or exc.__context__) is not None:
        cause = exc.__cause__ or exc.__context__
    text = exception_text(cause)
    comps = (sc.controller, sc.reference, sc.sensors, *sc.disturbances)
    names = ", ".join(sorted({class_label(type(c)) for c in comps if not own_kernel(type(c).kernel)})) or "kneelab's own"
    return KernelRaised(f"{sc.name}: a kernel raised {text} during the run (the kernels of {names}); run "
                        "kneelab.simulate(scenario, engine='python') to step into it, or kneelab.check_component on it", text)

