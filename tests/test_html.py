"""report.html without a browser: the Markdown tables, the page's one copy of plotly.js and no
network, the figures' data against the run's, the thinning, and the refusals. The pages in a real
browser: tests/test_html_browser.py."""

from __future__ import annotations

import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import kneelab
from kneelab.cli import main
from kneelab.errors import ConfigError
from kneelab.report import html as H

ROOT = Path(__file__).resolve().parents[1]


class Cells(HTMLParser):
    """The text of every table cell, row by row."""

    def __init__(self):
        super().__init__()
        self.rows, self._cell = [], None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = ""

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.rows[-1].append(self._cell)
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data


def cells(html: str) -> list[list[str]]:
    p = Cells()
    p.feed(html)
    return p.rows


def specs(html: str) -> dict:
    """{figure id: its plotly spec} of a page."""
    return {m.group(1): json.loads(m.group(2)) for m in
            re.finditer(r'<script type="application/json" id="([\w-]+)-spec">(.*?)</script>', html, re.S)}


# ------------------------------------------------------------------------------------------ Markdown
def test_markdown_tables_headings_lists_and_inline():
    md = ("# Title\n\nSome *em* and **bold** and `code` text\ncontinued.\n\n- one\n- two <b>\n  more\n\n"
          "| a | b |\n|---|---|\n| 1 | x < y |\n| 2 | **z** |\n\n![fig](fig.png)\n\n## Next\n")
    out = H.markdown_html(md)
    assert "<h1>Title</h1>" in out and "<h2>Next</h2>" in out
    assert "<em>em</em>" in out and "<strong>bold</strong>" in out and "<code>code</code>" in out
    assert "<p>Some <em>em</em> and <strong>bold</strong> and <code>code</code> text continued.</p>" in out
    assert "<ul><li>one</li><li>two &lt;b&gt; more</li></ul>" in out
    assert cells(out) == [["a", "b"], ["1", "x < y"], ["2", "z"]]
    assert "<strong>z</strong>" in out and "fig.png" not in out  # images left to the interactive figures
    assert H.markdown_html("# a\n\n### b", shift=1) == "<h2>a</h2>\n<h4>b</h4>"  # the page's title is its <h1>


text = st.text(st.characters(blacklist_categories=("Cs", "Cc"), blacklist_characters="|*`\\"), min_size=1, max_size=12).map(str.strip).filter(bool)


@given(st.integers(1, 5).flatmap(lambda n: st.tuples(st.lists(text, min_size=n, max_size=n),
                                                     st.lists(st.lists(text, min_size=n, max_size=n), max_size=6))))
def test_any_markdown_table_keeps_its_cells(table):
    head, rows = table
    md = "| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n" + "".join("| " + " | ".join(r) + " |\n" for r in rows)
    assert cells(H.markdown_html(md)) == [head] + rows


def test_the_reports_markdown_keeps_every_table_row():
    from kneelab.compare import report_md

    rows = [{"controller": c, "scenario": "walk", "runs": 3, "diverged": 0, **{k: 1.5 for k in (
        "rms_knee_deg_p50", "rms_knee_deg_p95", "rms_q2_deg_p50", "rms_torque_Nm_p50", "rms_torque_rate_Nm_s_p50",
        "saturated_fraction_p50", "rms_knee_deg_p50_lo", "rms_knee_deg_p50_hi", "rms_knee_deg_p95_lo", "rms_knee_deg_p95_hi")}}
            for c in ("A", "B <1>")]
    md = report_md("s", rows, 3, "no uncertainty")
    got = cells(H.markdown_html(md))
    assert [r[0] for r in got] == ["controller", "A", "B <1>"]
    assert len({len(r) for r in got}) == 1


# ------------------------------------------------------------------------------------------ the page
def _page(**kw):
    p = H.Page("t <x>", "test", **kw)
    p.selector("g", ["f"], ["a", "b"], value="a")
    p.figure("f", [H.line([0, 1, 2], [1, 2, float("nan")], "A", "a"), H.line([0, 1], [2, 1], "B", "b")], {"title": {"text": "x"}})
    return p


def test_plotly_js_once_and_nothing_fetched():
    from plotly.offline import get_plotlyjs

    p = _page()
    p.figure("g2", [H.line([0, 1], [0, 1], "C")], {})
    out = p.render()
    js = get_plotlyjs()
    assert out.count(js[:2000]) == 1 and len(out) < len(js) + 100_000
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=|<img[^>]+src=|@import", out)
    assert "<title>t &lt;x&gt;</title>" in out


def test_provenance_footer_and_its_refusal():
    out = _page(provenance={"kneelab": "0.2.0", "command": "kneelab simulate <x>"}).render()
    assert '<footer class="kl-provenance">kneelab: 0.2.0; command: kneelab simulate &lt;x&gt;</footer>' in out
    assert "kl-provenance" not in _page().render()
    with pytest.raises(ConfigError, match="provenance = 'v1' must be a dict"):
        H.Page("t", "test", provenance="v1")


def test_bad_figure_ids_and_properties_are_refused():
    p = _page()
    with pytest.raises(ConfigError, match="figure id 'f' must be a new name"):
        p.figure("f", [], {})
    with pytest.raises(ConfigError, match="figure id '1 x'"):
        p.figure("1 x", [], {})
    with pytest.raises(ValueError, match="colour"):  # plotly checks every property name
        p.figure("g", [{"type": "scatter", "x": [1], "y": [1], "colour": "red"}], {})
    with pytest.raises(ConfigError, match="2 titles for 1 rows"):
        p.details("d", ["a"], [[1]], titles=["x", "y"])


def test_figure_data_json_nan_as_null_seven_digits_and_script_safe():
    p = H.Page("t", "test")
    p.figure("f", [H.line(np.array([0.0, 1.0, 2.0]), np.array([math.pi, np.inf, np.nan]), "a</script><b>")], {})
    out = p.render()
    spec = specs(out)["f"]
    assert spec["data"][0]["y"] == [3.141593, None, None]
    assert spec["data"][0]["name"] == "a</script><b>"
    assert out.count("</script>") == out.count("<script")  # the name cannot close its script


@given(st.integers(1, 20_000), st.integers(2, 5000))
def test_thin_keeps_the_ends_and_at_most_n_rows(m, n):
    x = np.arange(m, dtype=float)
    y = -x
    tx, ty = H.thin(x, y, n=n)
    assert len(tx) <= n and tx[0] == 0 and tx[-1] == m - 1
    assert np.all(np.diff(tx) > 0) and np.array_equal(ty, -tx)
    if m <= n:
        assert len(tx) == m


# ------------------------------------------------------------------------------------------ the commands' data
def test_simulate_report_draws_the_runs_own_samples(tmp_path, capsys):
    text = (ROOT / "examples" / "scenarios" / "paper-abc.toml").read_text().replace("duration = 10.0", "duration = 0.5")
    sc = tmp_path / "abc.toml"
    sc.write_text(text)
    out = tmp_path / "o"
    assert main(["simulate", str(sc), "--out", str(out), "--quiet"]) == 0
    r = kneelab.Result.from_dir(out)
    f = specs((out / "report.html").read_text())
    assert {"fig-joints", "fig-errors", "fig-torque"} <= set(f)
    tr = {t["name"]: t for t in f["fig-joints"]["data"]}
    t, q1, q2 = H.thin(r.t, r.q[:, 0], r.q[:, 1])
    np.testing.assert_allclose(tr["θ1"]["x"], t, rtol=1e-6)
    np.testing.assert_allclose(tr["θ1"]["y"], np.degrees(q1), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(tr["θ2"]["y"], np.degrees(q2), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(tr["knee flexion θ1 − θ2"]["y"], np.degrees(q1 - q2), rtol=1e-6, atol=1e-9)
    err = {t["name"]: t for t in f["fig-errors"]["data"]}
    np.testing.assert_allclose(err["error θ1"]["y"], np.degrees(H.thin(r.q[:, 0] - r.q_ref[:, 0])), rtol=1e-6, atol=1e-9)
    tau = {t["name"]: t for t in f["fig-torque"]["data"]}
    np.testing.assert_allclose(tau["τ2"]["y"], H.thin(r.tau[:, 1]), rtol=1e-6, atol=1e-9)
    assert [t["meta"]["group"] for t in f["fig-joints"]["data"][:4]] == ["thigh (link 1)"] * 2 + ["knee joint (link 2)"] * 2
    html = (out / "report.html").read_text()
    got = dict(r[:2] for r in cells(html) if len(r) == 2)
    m = json.loads((out / "metrics.json").read_text())
    assert got["success"] == str(m["success"]) and got["rms_error"] == ", ".join(f"{v:.6g}" for v in m["rms_error"])


def test_stability_map_report_gives_the_absolute_gamma(tmp_path):
    page = H.stability_page("s", [(200.0, 0.5), (1000.0, 2.0)], gamma=[10.0, 30.0]).render()
    f = specs(page)["fig-stability"]
    assert [t["y"] for t in f["data"]] == [[0.5, 2.0], [5.0, 20.0], [15.0, 60.0]]
    assert cells(page)[1:] == [["200", "0.5", "5", "15"], ["1000", "2", "20", "60"]]


def test_write_streams_the_same_bytes_as_render():
    import io

    p = _page(provenance={"kneelab": "0.2.0"})
    buf = io.BytesIO()
    p.write(buf)
    assert buf.getvalue() == p.render().encode("utf-8")
