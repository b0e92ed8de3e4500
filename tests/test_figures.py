"""Figures a reviewer accepts (issue 21): mathtext, zoom panels, honest box plots, the stability
map's units, tune's convergence figure, and PNG/PDF/SVG; and report text that neither overstates
nor repeats."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.errors import ConfigError
from kneelab.report import figures, pct, printed_pct


def _run(n=2001, T=10.0, seed=0):
    """A Result-like run: what the Table III figures read."""
    t = np.linspace(0, T, n)
    rng = np.random.default_rng(seed)
    q_ref = np.stack([0.5 * np.sin(t), 0.5 * np.sin(t)], axis=1)
    q = q_ref + 0.01 * np.exp(-10 * t)[:, None] * rng.standard_normal((1, 2))
    qd_ref = np.stack([0.5 * np.cos(t)] * 2, axis=1)
    F = np.tile([1.2, 0.58], (n, 1))
    return SimpleNamespace(t=t, q=q, qd=qd_ref + 0.001, q_ref=q_ref, qd_ref=qd_ref, tau=np.sin(t)[:, None] * [5, 2],
                           disturbance=F, estimate=F * (1 - np.exp(-20 * t))[:, None], success=True, message="")


def _texts(fig) -> list[str]:
    """Every text a figure shows: titles, axis labels, tick labels, legends, free text."""
    from matplotlib.text import Text

    fig.canvas.draw()
    return [a.get_text() for a in fig.findobj(Text) if a.get_text()]


def _ascii_math(texts):
    bad = []
    for s in texts:
        if ("theta" in s and "\\theta" not in s) or "+-" in s or "F^" in s or "dtheta" in s or "tau" in s and "\\tau" not in s:
            bad.append(s)
    return bad


def test_every_table3_figure_writes_its_mathematics_in_mathtext():
    r = {"BC": _run(seed=1), "ABC": _run(seed=2)}
    figs = [figures.open_loop(_run(), _run()), figures.torque(r, 0, 100.0), figures.tracking(r, 0, "position"),
            figures.tracking(r, 1, "velocity"), figures.estimate(r["ABC"])]
    for fig in figs:
        texts = _texts(fig)
        assert not _ascii_math(texts), _ascii_math(texts)
    ol = figs[0]
    labels = [ax.get_ylabel() for ax in ol.axes]
    assert r"$\theta_1$ [deg]" in labels and r"$\dot\theta_2$ [deg/s]" in labels
    assert r"$\pm$" in figs[1].axes[0].get_title()
    est = [ax.get_ylabel() for ax in figs[4].axes]
    assert all(r"\hat F" in y and "[N m]" in y for y in est)  # not just "[N m]"
    assert any(r"$\hat F_1$" in t for t in _texts(figs[4]))


def test_the_disturbance_figure_title_does_not_collide_with_the_panels():
    fig = figures.estimate(_run())
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    sup = fig._suptitle.get_window_extent(r)
    for ax in fig.axes:
        assert not sup.overlaps(ax.title.get_window_extent(r))
        assert not sup.overlaps(ax.get_window_extent(r))


def test_error_panels_keep_their_labels_clear_of_the_ticks():
    fig = figures.tracking({"BC": _run(), "ABC": _run(seed=3)}, 0, "position")
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for ax in fig.axes[len(fig.axes) // 3:]:  # the error rows
        label = ax.yaxis.label.get_window_extent(r)
        for t in ax.get_yticklabels():
            if t.get_text():
                assert not label.overlaps(t.get_window_extent(r)), ax.get_ylabel()


def test_zoom_panels_show_the_first_half_second():
    r = {"BC": _run(seed=1), "ABC": _run(seed=2)}
    tor = figures.torque(r, 1, 100.0)
    assert [ax.get_xlim() for ax in tor.axes] == [tor.axes[0].get_xlim(), (0.0, 0.5)]
    assert tor.axes[0].get_xlim()[1] >= 10.0
    tr = figures.tracking(r, 0, "position")
    grid = np.array(tr.axes).reshape(3, 2)
    assert all(ax.get_xlim() == (0.0, 0.5) for ax in grid[2])
    assert all(ax.get_xlim()[1] >= 10.0 for ax in grid[1])
    est = figures.estimate(r["ABC"])
    assert [ax.get_xlim() for ax in est.axes[2:]] == [(0.0, 0.5), (0.0, 0.5)]
    # the zoom's y range is the data inside the window (a transient of 0.01 is not flattened by 10 s of data)
    z = grid[2, 0]
    lo, hi = z.get_ylim()
    e = (r["BC"].q[:, 0] - r["BC"].q_ref[:, 0]) * figures.DEG
    inside = e[r["BC"].t <= 0.5]
    assert lo <= inside.min() and inside.max() <= hi and (hi - lo) < 1.3 * (inside.max() - inside.min())
    assert len(figures.torque(r, 0, 100.0, zoom=None).axes) == 1


def _box_data():
    return {"narrow": [("A", np.array([11.0, 12.0, 14.0, 20.0, 13.0])), ("B", np.array([15.0, 16.0, 18.0]))],
            "wide": [("A", np.array([0.5, 1.0, 2.0])), ("B", np.array([30.0, 40.0]))]}


def test_box_plots_are_linear_over_a_narrow_range_with_the_runs_as_points_and_n():
    fig = figures.boxes(_box_data(), "knee RMS error [deg]")
    narrow, wide = fig.axes
    assert narrow.get_yscale() == "linear" and wide.get_yscale() == "log"  # 20/11 against 80
    pts = np.vstack([c.get_offsets() for c in narrow.collections])
    assert len(pts) == 8 and sorted(pts[:, 1]) == sorted([11.0, 12.0, 14.0, 20.0, 13.0, 15.0, 16.0, 18.0])
    xa = pts[np.isin(pts[:, 1], [11.0, 12.0, 14.0, 20.0, 13.0]), 0]
    assert np.all(np.abs(xa - 1) < 0.2) and len(set(xa)) == 5  # jittered about its box
    tops = [t.get_text() for t in narrow.child_axes[0].get_xticklabels()]
    assert tops == ["n = 5", "n = 3"]
    again = figures.boxes(_box_data(), "x")
    assert np.vstack([c.get_offsets() for c in again.axes[0].collections]).tobytes() == pts.tobytes()  # seeded
    assert figures.save(fig, "png") == figures.save(figures.boxes(_box_data(), "knee RMS error [deg]"), "png")


def test_figure_formats_keep_the_stem_and_write_what_they_say():
    assert figures.figure_name("fig8_position_link1.png", "svg") == "fig8_position_link1.svg"
    assert figures.figure_name("box_rms_knee_deg.png", "pdf") == "box_rms_knee_deg.pdf"
    svg = figures.save(figures.boxes(_box_data(), "x"), "svg")
    assert svg.lstrip().startswith(b"<?xml") and b"<svg" in svg[:1000]
    assert figures.save(figures.boxes(_box_data(), "x"), "svg") == svg  # no date, fixed ids
    assert figures.save(figures.boxes(_box_data(), "x"), "pdf").startswith(b"%PDF")
    assert figures.save(figures.boxes(_box_data(), "x"), "png").startswith(b"\x89PNG")
    with pytest.raises(ConfigError, match="'jpg'"):
        figures.save(figures.boxes(_box_data(), "x"), "jpg")


# -- report numbers -----------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.floats(-1e-3, 1e-3, allow_nan=False), st.integers(1, 5), st.booleans())
def test_a_percentage_that_rounds_to_zero_has_no_sign(v, digits, sign):
    text = pct(v, digits, sign)
    assert text.endswith(" %") and not text.startswith("-0." + "0" * digits + " ")
    assert math.isclose(float(text[:-2]), round(v, digits), abs_tol=10.0 ** -digits)
    assert pct(-0.0001) == "0.000 %" and pct(-0.0001, 3, True) == "0.000 %" and pct(0.25, 2, True) == "+0.25 %"


def test_the_papers_printed_rates_print_as_printed():
    assert [printed_pct(v) for v in (94.887, 99.1857, 99.7871)] == ["94.887 %", "99.1857 %", "99.7871 %"]


def test_table3_markdown_has_no_negative_zero_and_one_format_per_column():
    from kneelab.report import _md_table

    t = {"bc_rms": [0.02744, 0.06229], "abc_rms": [1.403e-4, 5.072e-5], "enhancement_pct": [-1e-5, 99.9],
         "both_links_rms": [0.05, 1e-4], "both_links_enhancement_pct": 99.8}
    md = _md_table(t)
    assert "-0.000" not in md and "| 0.000 % |" in md
    assert "94.887 %" in md and "94.8870" not in md
