"""The generated key tables of ``docs/scenario-files.md``: every registered component's keys,
``[sensors]``' and ``[simulation]``'s (the Scenario's param() fields). Above the schema, the
components and the scenario it documents (``kneelab.schema`` renders one class's table,
:func:`kneelab.schema.keys_markdown`).

``docs/scenario-files.md`` holds :func:`markdown_tables` between its ``<!-- keys -->`` markers;
``docs/compare.md`` :func:`suite_tables` (a suite's ``[suite]`` and ``[[controller]]`` label),
``docs/tuning.md`` :func:`tuning_tables` (``[tuning]``, ``[tuning.cost]``),
:func:`benchmark_tuning_table` and :func:`optimizer_options_tables`; a test checks that each is current. Regenerate every generated block with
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


def tuning_tables() -> str:
    """The keys of ``[tuning]`` and ``[tuning.cost]`` (``docs/tuning.md``'s ``<!-- tuning-keys -->``)."""
    from .tuning.problem import CostWeights, TuningKeys

    return (f"### `[tuning]`\n\n{keys_markdown(TuningKeys)}\n\n"
            f"### `[tuning.cost]`\n\n(no table: `tracking = 1`; a part the table does not name weighs 0; at least one "
            f"weight must be > 0)\n\n{keys_markdown(CostWeights)}\n")


def benchmark_tuning_table() -> str:
    """The keys of a benchmark suite's ``[tuning]`` (``docs/tuning.md``'s ``<!-- benchmark-tuning-keys -->``)."""
    from .tuning.benchmark import BenchmarkTuning

    return keys_markdown(BenchmarkTuning) + "\n"


def optimizer_options_tables() -> str:
    """The options of every optimizer (``make_optimizer(name, ..., **options)``, ``minimize``), from
    each optimizer's ``Options`` (``docs/tuning.md``'s ``<!-- optimizer-options -->``)."""
    from .tuning.optimizers import MULTI_OBJECTIVE, OPTIMIZERS

    out = []
    for name, cls in {**OPTIMIZERS, **MULTI_OBJECTIVE}.items():
        out.append(f"#### `{name}`\n")
        out.append((keys_markdown(cls.Options) if spec_fields(cls.Options) else "(no options)") + "\n")
    return "\n".join(out)


def suite_tables() -> str:
    """The keys of a suite's ``[suite]`` and its ``[[controller]]``'s own (``docs/compare.md``'s ``<!-- suite-keys -->``)."""
    from .compare import SuiteController, SuiteKeys

    return (f"### `[suite]`\n\n{keys_markdown(SuiteKeys)}\n\n"
            f"### `[[controller]]` (besides the controller's `type` and keys)\n\n{keys_markdown(SuiteController)}\n")
