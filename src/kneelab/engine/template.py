"""Where the engine's template is: :mod:`.loop_template`, the one simulation loop written as a real
Python module (ruff and pyflakes read it), which :mod:`.codegen` renders with a scenario's kernels
through the one generator, :func:`.generate.render` (the runtime's tick renders
:mod:`kneelab.runtime.tick_template` through it too). The template is not imported: its text is
read from its file, and that text is part of every engine's key (:func:`.codegen.loop_hash`).
"""

from __future__ import annotations

from .generate import template_path, template_text

#: the template module of every engine (compiled and Python)
MODULE = "kneelab.engine.loop_template"

#: part of every engine's key, with the template's text: raise it to retire every cached engine
TEMPLATE_VERSION = "14"

#: the template's file
PATH = template_path(MODULE)


def __getattr__(name: str):
    if name == "SOURCE":  # the template's code (its text after the module docstring), read when asked for
        text = template_text(MODULE)
        return text[text.index('"""', 3) + 3:] if text.startswith('"""') else text
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
