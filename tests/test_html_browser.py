"""Every kind of report.html opened in a real browser (headless Chromium, through Playwright): no
console error, the expected figures and traces drawn, a selector and a click change what is shown,
and a screenshot that is not blank. A page whose trace lost its data must fail the same check.

The system's Chromium is used (``executable_path``; Playwright's own browser download is not used).
Where no Chromium or no Playwright is installed the tests skip and say why; CI (.ci/run) installs both
and sets ``KNEELAB_REQUIRE_BROWSER=1``, with which a missing one is an error instead.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from kneelab.cli import main

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)

WALK = """[model]
gravity = 'down'
actuated = 'knee'
[reference]
type = 'gait'
speed = '{speed}'
[[disturbance]]
type = 'gait-moment'
speed = '{speed}'
[sensors]
position_noise = 0.0005
[simulation]
duration = 0.4
control_period = 0.002
"""

COMPARE = """[suite]
name = "tiny"
scenarios = ["walk.toml", "fast.toml"]
seeds = 3
[[controller]]
label = "PID"
type = "pid"
[[controller]]
label = "BC"
type = "backstepping"
[uncertainty]
distribution = "uniform"
m2 = 0.2
seed = 1
"""

BENCH = COMPARE.replace('scenarios = ["walk.toml", "fast.toml"]', 'scenarios = ["walk.toml"]').replace("seeds = 3", "seeds = 2") + """
[tuning]
popsize = 8
holdout = ["fast.toml"]
holdout_draws = 3
objectives = ["tracking", "torque"]
[tuning.bounds.BC]
c3 = [1.0, 60.0]
c4 = [1.0, 60.0]
"""

TUNE = WALK.format(speed="free").replace("[reference]", "[controller]\ntype = 'pid'\n[reference]") + """
[tuning]
bounds = { kp2 = [10.0, 400.0], kd2 = [0.5, 30.0] }
popsize = 8
draws = 2
holdout_draws = 0
objectives = ["tracking", "torque"]
"""


def _skip_reason():
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install playwright; CI installs it with the test extra)"
    if CHROMIUM is None:
        return "no chromium on PATH (apt-get install chromium; .ci/run installs it)"
    return None


if _skip_reason() is not None and os.environ.get("KNEELAB_REQUIRE_BROWSER") == "1":  # .ci/run sets it: CI must run them
    raise RuntimeError(f"KNEELAB_REQUIRE_BROWSER=1 but {_skip_reason()}")
pytestmark = pytest.mark.skipif(_skip_reason() is not None, reason=_skip_reason() or "")


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """Every command's output folder, from small runs: {kind: folder}."""
    d = tmp_path_factory.mktemp("html")
    (d / "walk.toml").write_text(WALK.format(speed="free"))
    (d / "fast.toml").write_text(WALK.format(speed="fast"))
    (d / "suite.toml").write_text(COMPARE)
    (d / "bench.toml").write_text(BENCH)
    (d / "tune.toml").write_text(TUNE)
    fault = (EX / "faults" / "stuck.toml").read_text().replace("duration = 4.0", "duration = 2.6")
    (d / "stuck.toml").write_text(fault)
    return d


def _run(args) -> None:
    assert main([str(a) for a in args]) == 0, args


def _folder(outputs, kind):
    out = outputs / kind
    if (out / "report.html").is_file():
        return out
    if kind == "simulate":
        _run(["simulate", outputs / "stuck.toml", "--out", out, "--quiet"])
    elif kind == "run":
        _run(["run", EX / "scenarios" / "walk-knee-free.toml", "--rate", "500", "--duration", "1.2", "--out", out, "--quiet"])
    elif kind == "stability-map":
        _run(["stability-map", EX / "scenarios" / "paper-abc-vector.toml", "--rates", "500,1000", "--out", out])
    elif kind == "compare":
        _run(["compare", outputs / "suite.toml", "--out", out, "--quiet"])
    elif kind == "tune":
        _run(["tune", outputs / "tune.toml", "--optimizer", "nsga2", "--budget", "24", "--seeds", "1", "--out", out, "--quiet"])
    elif kind == "benchmark":
        _run(["benchmark", outputs / "bench.toml", "--budget", "16", "--seeds", "1", "--out", out, "--quiet"])
    elif kind == "reproduce":
        _run(["reproduce", "--out", out])
    return out


# ------------------------------------------------------------------------------------------ the check
def open_report(browser, path: Path):
    """(page, console errors) of ``path`` opened and drawn; the caller closes the page."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    page.on("request", lambda r: errors.append(f"network request: {r.url}") if not r.url.startswith(("file:", "data:", "blob:", "about:")) else None)
    page.goto(path.resolve().as_uri())
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    return page, errors


def figure_state(page) -> dict:
    """{figure id: [(trace name, visible, number of points), ...]} as the browser holds them."""
    return page.evaluate("""() => {
        const out = {};
        document.querySelectorAll('.kl-fig').forEach(gd => {
            out[gd.id] = (gd.data || []).map(t => {
                const y = t.y || t.values || [];
                const n = Array.from(y).filter(v => typeof v === 'number' && isFinite(v)).length;
                return [t.name || '', t.visible === undefined ? true : t.visible, n];
            });
        });
        return out;
    }""")


def check_report(browser, path: Path, expect: dict, select: tuple | None = None, click: tuple | None = None):
    """Assert what every report must show. ``expect`` = {figure id: [a substring of a trace name, ...]}
    (each figure drawn with those traces, every drawn trace with points); ``select`` = (figure id,
    option) chosen in the figure's selector must change which traces are visible; ``click`` = (figure
    id, details id), or a list of them: a real mouse click on one of the figure's points must change
    the details shown."""
    from PIL import Image

    page, errors = open_report(browser, path)
    try:
        assert errors == [], errors
        state = figure_state(page)
        for fid, names in expect.items():
            assert fid in state, f"{path.name}: no figure {fid}; figures: {sorted(state)}"
            drawn = page.locator(f"#{fid} .main-svg").count()
            assert drawn >= 1, f"{fid} not drawn"
            for n in names:
                assert any(n in t[0] for t in state[fid]), f"{fid}: no trace named like {n!r}: {[t[0] for t in state[fid]]}"
            for name, _visible, npts in state[fid]:
                assert npts > 0, f"{fid}: trace {name!r} has no finite point"
            layers = page.locator(f"#{fid} .scatterlayer .trace, #{fid} .boxlayer .trace, #{fid} .barlayer .trace").count()
            assert layers >= 1, f"{fid}: no trace in the SVG"
        if select is not None:
            fid, option = select
            sel = page.locator(f"select.kl-select[data-figs*='{fid}']").first
            before = [t[1] for t in figure_state(page)[fid]]
            sel.select_option(option)
            page.wait_for_timeout(100)
            after = figure_state(page)[fid]
            assert [t[1] for t in after] != before, f"choosing {option!r} changed nothing in {fid}"
            shown = [t[0] for t in after if t[1] is True]
            assert shown, f"choosing {option!r} hid every trace of {fid}"
        for fid, did in ([click] if isinstance(click, tuple) else click or []):
            before = page.get_attribute(f"#{did}", "data-shown")
            text = page.inner_text(f"#{did}")
            points = page.locator(f"#{fid} .scatterlayer .trace .points path.point, #{fid} .boxlayer .trace path.point")
            n = points.count()
            assert n >= 2, f"{fid}: {n} clickable points"
            for k in range(n):  # the first point whose details are not those shown already
                points.nth(k).scroll_into_view_if_needed()
                box = points.nth(k).bounding_box()
                if box is None or box["width"] == 0:
                    continue
                page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                page.wait_for_timeout(30)
                page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                page.wait_for_timeout(50)
                if page.get_attribute(f"#{did}", "data-shown") not in (before, None):
                    break
            else:
                raise AssertionError(f"no click on a point of {fid} changed the details {did} (shown: {before})")
            assert page.locator(f"#{did} .kl-detail-table td").count() >= 2
            assert page.inner_text(f"#{did}") != text, f"the details {did} read the same after the click"
        page.evaluate("window.scrollTo(0, 0)")
        shot = np.asarray(Image.open(io.BytesIO(page.screenshot(full_page=True))).convert("RGB"), dtype=int)
        flat = shot.reshape(-1, 3)
        code = (flat[:, 0] << 16) | (flat[:, 1] << 8) | flat[:, 2]
        colours, counts = np.unique(code, return_counts=True)
        ground = flat[np.argmax(code == colours[np.argmax(counts)])]  # the page's background
        ink = float(np.mean(np.max(np.abs(flat - ground), axis=1) > 40))
        assert len(colours) > 50 and ink > 0.01, f"the screenshot looks blank ({len(colours)} colours, {ink:.2%} drawn)"
        assert errors == [], errors
    finally:
        page.close()


# ------------------------------------------------------------------------------------------ one test per kind
def test_simulate_report_with_faults(browser, outputs):
    out = _folder(outputs, "simulate")
    html = (out / "report.html").read_text()
    assert "supervisor events" in html and "stuck (joint 2)" in html
    check_report(browser, out / "report.html",
                 {"fig-joints": ["reference θ1", "θ2", "supervisor events"], "fig-cycle": ["gait data ±1 SD", "reference"],
                  "fig-torque": ["τ2"], "fig-errors": ["error θ2"]},
                 select=("fig-joints", "knee joint (link 2)"))


def test_run_report_has_the_loop_timing(browser, outputs):
    out = _folder(outputs, "run")
    check_report(browser, out / "report.html", {"fig-joints": ["θ2"], "fig-timing": ["start lateness"], "fig-torque": ["τ2"]},
                 select=("fig-joints", "knee flexion"))


def test_stability_map_report(browser, outputs):
    out = _folder(outputs, "stability-map")
    check_report(browser, out / "report.html", {"fig-stability": ["factor on the scenario's γ", "absolute γ2"]},
                 select=("fig-stability", "*"))


def test_compare_report_selects_the_plant_and_shows_a_clicked_run(browser, outputs):
    out = _folder(outputs, "compare")
    check_report(browser, out / "report.html",
                 {"fig-cycle": ["gait data ±1 SD", "PID", "BC", "reference"], "fig-box-rms_knee_deg": ["PID (n = ", "BC (n = "]},
                 select=("fig-cycle", "fast"), click=("fig-box-rms_knee_deg", "det-run"))
    assert "<table" in (out / "report.html").read_text()  # report.md's tables


def test_tune_report_a_click_on_the_front_or_the_convergence_shows_the_evaluation(browser, outputs):
    out = _folder(outputs, "tune")
    check_report(browser, out / "report.html",
                 {"fig-convergence": ["nsga2: median best so far", "start gains' cost", "nsga2: every evaluation"],
                  "fig-pareto": ["Pareto front", "every stable evaluation", "chosen"]},
                 select=("fig-evaluations", "tracking"), click=[("fig-pareto", "det-eval"), ("fig-convergence", "det-eval")])


def test_benchmark_report_with_its_pareto_fronts(browser, outputs):
    out = _folder(outputs, "benchmark")
    check_report(browser, out / "report.html",
                 {"fig-cycle": ["PID given", "BC tuned"], "fig-gains": ["BC given", "BC tuned"], "fig-fronts": ["PID", "BC"]},
                 select=("fig-gains", "BC"), click=[("fig-box-rms_knee_deg", "det-run"), ("fig-fronts", "det-front")])
    assert (out / "tune" / "BC" / "report.html").is_file()  # and each tuning's own


def test_reproduce_report(browser, outputs):
    out = _folder(outputs, "reproduce")
    check_report(browser, out / "report.html",
                 {"fig-position": ["desired θ1", "BC (9/9/9/9), per-link: θ1", "ABC (11/12/15/20), vector: θ1"],
                  "fig-estimate": ["estimate F̂1"], "fig-open-loop": ['gravity="up"']},
                 select=("fig-position", "ABC (11/12/15/20), per-link"))


# ------------------------------------------------------------------------------------------ the check can fail
def _break(html: str, fid: str, trace: int, how) -> str:
    m = re.search(rf'<script type="application/json" id="{fid}-spec">(.*?)</script>', html, re.S)
    spec = json.loads(m.group(1))
    how(spec["data"][trace])
    return html[:m.start(1)] + json.dumps(spec).replace("</", "<\\/") + html[m.end(1):]


@pytest.mark.parametrize("how", [lambda t: t.update(y=[]), lambda t: t.update(y=[None] * len(t["y"]))], ids=["empty", "all-null"])
def test_a_broken_trace_fails_the_check(browser, outputs, tmp_path, how):
    out = _folder(outputs, "simulate")
    bad = tmp_path / "report.html"
    bad.write_text(_break((out / "report.html").read_text(), "fig-torque", 1, how))
    with pytest.raises(AssertionError, match="empty trace|no finite point"):
        check_report(browser, bad, {"fig-torque": ["τ2"]})


def test_a_selector_that_changes_nothing_fails_the_check(browser, outputs, tmp_path):
    out = _folder(outputs, "stability-map")
    html = (out / "report.html").read_text()
    bad = tmp_path / "report.html"  # the traces' groups dropped: every one always shown, the selector does nothing
    bad.write_text(re.sub(r'"meta":\{"group":"[^"]*"\}', '"meta":{}', html))
    with pytest.raises(AssertionError, match="changed nothing"):
        check_report(browser, bad, {"fig-stability": ["factor"]}, select=("fig-stability", "factor on the scenario's γ"))


def test_a_click_that_shows_nothing_fails_the_check(browser, outputs, tmp_path):
    out = _folder(outputs, "compare")
    bad = tmp_path / "report.html"  # the points' indices dropped: a click has nothing to show
    bad.write_text(re.sub(r',"customdata":\[[0-9,]*\]', "", (out / "report.html").read_text()))
    with pytest.raises(AssertionError, match="no click on a point"):
        check_report(browser, bad, {"fig-box-rms_knee_deg": ["PID"]}, click=("fig-box-rms_knee_deg", "det-run"))
