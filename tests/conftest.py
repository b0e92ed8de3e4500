import signal

import numpy as np
import pytest
from hypothesis import settings

import kneelab

settings.register_profile("ci", max_examples=60, deadline=None)
settings.load_profile("ci")

# Ctrl-C and hang-up are what several tests send (to this process or to a child): a harness that
# starts the suite with them ignored (nohup, a background job of a non-interactive shell) would
# leave them ignored here and in every child, so give this process the defaults back (a child then
# starts with SIG_DFL, as under a terminal or CI).
for _sig, _handler in ((signal.SIGINT, signal.default_int_handler), (signal.SIGHUP, signal.SIG_DFL)):
    if signal.getsignal(_sig) is signal.SIG_IGN:
        signal.signal(_sig, _handler)


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run the tests marked slow (the long campaigns; CI runs them)")


#: the files whose tests take longest (most of it compiling engines, or commands run one after another):
#: collected first, so that pytest-xdist's workers start them first and the run does not end on one
#: of them while the other worker idles (the order of the other files and of the tests in a file is kept)
LONG_FILES = ("test_readme.py", "test_compare.py", "test_plugins.py", "test_tuning.py", "test_benchmarks.py",
              "test_speed_walks.py", "test_engine.py", "test_cli.py", "test_knee_only.py", "test_html_browser.py",
              "test_notebooks.py")


def pytest_collection_modifyitems(config, items):
    """The long files first (:data:`LONG_FILES`). Tests marked slow are skipped unless asked for:
    --runslow, or a -m expression naming slow (`pytest -m slow` runs the slow set alone, as .ci/run
    does after the default run)."""
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda it: rank.get(it.path.name, len(LONG_FILES)))  # stable: the rest keep their order
    if config.getoption("--runslow") or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow or pytest -m slow (CI runs them)")
    for item in items:
        if item.get_closest_marker("slow") is not None:
            item.add_marker(skip)


_SIGNALS = [getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)]


@pytest.fixture(autouse=True)
def _signal_handlers_put_back():
    """Many tests call kneelab.cli.main() in this process; it installs SIGTERM/SIGHUP handlers for
    the command and puts the old ones back. Whatever a test does, the next one starts with the
    handlers this one started with."""
    before = {s: signal.getsignal(s) for s in _SIGNALS}
    yield
    for s, h in before.items():
        if signal.getsignal(s) is not h and h is not None:
            signal.signal(s, h)


@pytest.fixture(scope="session")
def leg():
    return kneelab.TwoLinkLeg(kneelab.LegParams.paper(), gravity="up")


def ref_at(reference, t):
    return reference(t)


def lyapunov_bc(result, gains):
    """V = 1/2|e1|^2 + 1/2|e2|^2 along a Result, e2 = (qd - qd_ref) + K1 e1."""
    K1 = np.array([gains[0], gains[2]])
    e1 = result.q - result.q_ref
    e2 = result.qd - result.qd_ref + K1 * e1
    return 0.5 * np.sum(e1 * e1 + e2 * e2, axis=1)
