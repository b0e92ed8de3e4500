"""The generated key tables of ``docs/scenario-files.md``: every registered component's keys,
``[sensors]``' and ``[simulation]``'s (the Scenario's param() fields). Above the schema, the
components and the scenario it documents (``kneelab.schema`` renders one class's table,
:func:`kneelab.schema.keys_markdown`).

``docs/scenario-files.md`` holds :func:`markdown_tables` between its ``<!-- keys -->`` markers; a
test checks that it is current. Regenerate every generated block with
``python scripts/gen_docs.py --write``.
"""

from __future__ import annotations

from .schema import REGISTRY, keys_markdown, spec_fields
from .scenario import Scenario
from .sensors import Sensors


def markdown_tables() -> str:
    """The key tables of every built-in registered component, of ``[sensors]`` and of ``[simulation]``, as Markdown."""
    out = []
    for kind, title in (("controller", "[controller]"), ("reference", "[reference]"), ("disturbance", "[[disturbance]]")):
        out.append(f"### `{title}` types\n")
        for name, cls in REGISTRY[kind].items():
            if not cls.__module__.startswith("kneelab."):
                continue  # a user's component is documented where it is written
            doc = (cls.__doc__ or "").strip().splitlines()[0]
            out.append(f"#### `type = \"{name}\"`\n\n{doc}\n")
            out.append(keys_markdown(cls) if spec_fields(cls) else "(no keys)")
            out.append("")
    out.append("### `[sensors]`\n")
    out.append(keys_markdown(Sensors))
    out.append("\n### `[simulation]`\n")
    out.append(keys_markdown(Scenario))
    return "\n".join(out) + "\n"
