"""Figures from Results (compute first, plot here). Angles are shown in degrees; that is the
only place they are converted."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DEG = 180.0 / np.pi
from ..cliutil import FIGURE_FORMATS as FORMATS  # noqa: E402, F401  (png, pdf, svg: what ``--format`` offers)
ZOOM = (0.0, 0.5)  #: [s] the window of a zoom panel: the adaptive controller's transient in Table III's runs
JITTER_SEED = 20260  #: the box plots' jitter of the points: the same positions, the same bits, every run
#: per format: matplotlib's metadata that makes the file the same bytes for the same figure (no date)
_METADATA = {"png": {"Software": None}, "pdf": {"CreationDate": None, "Producer": None}, "svg": {"Date": None}}


def check_format(fmt) -> str:
    """``fmt`` if it is one of :data:`FORMATS`, else a ConfigError naming it."""
    from ..cliutil import figure_format_error

    why = figure_format_error(fmt)
    if why is not None:
        from ..errors import ConfigError

        raise ConfigError(why)
    return fmt


def figure_name(name: str, fmt: str = "png") -> str:
    """A figure's file name in format ``fmt``: the stem kept, the extension changed
    (``fig8_position_link1.png`` -> ``fig8_position_link1.svg``)."""
    check_format(fmt)
    stem = name[: -len(".png")] if name.endswith(".png") else name
    return f"{stem}.{fmt}"


def save(fig, fmt: str = "png") -> bytes:
    """The figure as the bytes of a PNG, PDF or SVG file (:data:`FORMATS`); closes it. The same
    figure gives the same bytes (no date in the file, SVG ids from a fixed salt)."""
    check_format(fmt)
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "kneelab", "svg.fonttype": "path"}):
        fig.savefig(buf, format=fmt, dpi=110, bbox_inches="tight", metadata=_METADATA[fmt])
    plt.close(fig)
    return buf.getvalue()


def to_png(fig) -> bytes:
    return save(fig, "png")


def _zoom_limits(ax, t, ys, window=ZOOM):
    """Limit ``ax`` to ``window`` [s] in x and to the finite values of ``ys`` inside it in y."""
    ax.set_xlim(*window)
    inside = (np.asarray(t) >= window[0]) & (np.asarray(t) <= window[1])
    vals = [np.asarray(y)[inside[: len(y)]] for y in ys]
    vals = [v[np.isfinite(v)] for v in vals if v.size]
    vals = [v for v in vals if v.size]
    if vals:
        lo, hi = min(float(v.min()) for v in vals), max(float(v.max()) for v in vals)
        pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1e-9) * 0.1
        ax.set_ylim(lo - pad, hi + pad)


def _sci(ax):
    """Tick labels of a small quantity as a mantissa and one x10^k at the axis' top, so that long
    labels such as 0.00125 do not crowd the axis label."""
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useMathText=True)
    ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))


def open_loop(up, down=None):
    """The paper's Fig. 3: positions and velocities of both links, open loop from 10 deg."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True, layout="constrained")
    for j in range(2):
        axes[0, j].plot(up.t, up.q[:, j] * DEG, label='gravity="up" (paper)')
        axes[1, j].plot(up.t, up.qd[:, j] * DEG, label='gravity="up" (paper)')
        if down is not None:
            axes[0, j].plot(down.t, down.q[:, j] * DEG, "--", label='gravity="down" (hanging)')
            axes[1, j].plot(down.t, down.qd[:, j] * DEG, "--", label='gravity="down" (hanging)')
        axes[0, j].set_title(f"({'ab'[j]}) position, link {j + 1}")
        axes[1, j].set_title(f"({'cd'[j]}) velocity, link {j + 1}")
        axes[0, j].set_ylabel(rf"$\theta_{j + 1}$ [deg]")
        axes[1, j].set_ylabel(rf"$\dot\theta_{j + 1}$ [deg/s]")
        axes[1, j].set_xlabel("$t$ [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(r"Open-loop response from $\theta_1 = \theta_2 = 10^\circ$ ($\tau = 0$)")
    if not up.success:
        fig.text(0.5, -0.02, f"up: {up.message}", ha="center", fontsize=7)
    return fig


def torque(results: dict, joint: int, limit: float, zoom=ZOOM):
    """The control torque of one joint for each run, over the whole run and, in a second panel,
    over ``zoom`` [s] (None: no zoom panel)."""
    if zoom is None:
        fig, ax = plt.subplots(figsize=(9, 3.5), layout="constrained")
        panels = [ax]
    else:
        fig, panels = plt.subplots(1, 2, figsize=(12, 3.5), width_ratios=[3, 1.3], layout="constrained")
        ax = panels[0]
    for p in panels:
        for label, r in results.items():
            p.plot(r.t, r.tau[:, joint], label=label)
        p.axhline(limit, color="k", lw=0.5, ls=":")
        p.axhline(-limit, color="k", lw=0.5, ls=":")
        p.set_xlabel("$t$ [s]")
    finite = [v for r in results.values() for v in [r.tau[:, joint][np.isfinite(r.tau[:, joint])]] if v.size]
    if finite:  # a diverged run's non-finite samples would make the limits NaN
        lo, hi = min(float(v.min()) for v in finite), max(float(v.max()) for v in finite)
        pad = 0.1 * (hi - lo + 1e-9)
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_ylabel(rf"$\tau_{joint + 1}$ [N m]")
    ax.set_title(rf"Control torque, link {joint + 1} (saturation $\pm${limit:g} N m, outside the axes)")
    ax.legend()
    if zoom is not None:
        any_r = next(iter(results.values()))
        _zoom_limits(panels[1], any_r.t, [r.tau[:, joint] for r in results.values()], zoom)
        panels[1].set_title(f"zoom: {zoom[0]:g} to {zoom[1]:g} s", fontsize=9)
    return fig


def tracking(results: dict, joint: int, what: str = "position", zoom=ZOOM):
    """(a), (b), ... one column per controller: desired vs actual, the error below, and (unless
    ``zoom`` is None) the error over ``zoom`` [s] in a third row."""
    n = len(results)
    rows = 2 if zoom is None else 3
    fig, axes = plt.subplots(rows, n, figsize=(5 * n, 2.6 * rows + 0.4), squeeze=False, layout="constrained")
    sym = rf"\theta_{joint + 1}" if what == "position" else rf"\dot\theta_{joint + 1}"
    for c, (label, r) in enumerate(results.items()):
        if what == "position":
            act, des, unit = r.q[:, joint] * DEG, r.q_ref[:, joint] * DEG, "deg"
        else:
            act, des, unit = r.qd[:, joint] * DEG, r.qd_ref[:, joint] * DEG, "deg/s"
        axes[0, c].plot(r.t, des, "k--", lw=1, label="desired")
        axes[0, c].plot(r.t, act, lw=1, label="actual")
        axes[0, c].set_title(f"({'abcd'[c]}) {label}")
        axes[0, c].set_ylabel(f"${sym}$, ${sym}^d$ [{unit}]")
        axes[0, c].legend(fontsize=8)
        axes[0, c].sharex(axes[1, c])
        axes[0, c].tick_params(labelbottom=False)
        err = act - des
        axes[1, c].plot(r.t, err)
        axes[1, c].set_ylabel(f"error ${sym} - {sym}^d$ [{unit}]", labelpad=8)
        _sci(axes[1, c])
        axes[-1, c].set_xlabel("$t$ [s]")
        if zoom is not None:
            z = axes[2, c]
            z.plot(r.t, err, color="C1")
            _zoom_limits(z, r.t, [err], zoom)
            z.set_ylabel(f"error, first {zoom[1]:g} s [{unit}]", labelpad=8)
            _sci(z)
    fig.suptitle(f"{what.capitalize()} tracking, link {joint + 1}")
    return fig


def estimate(result, zoom=ZOOM):
    """The adaptive controller's estimate against the true disturbance, per link, and (unless
    ``zoom`` is None) the same over ``zoom`` [s] below."""
    rows = 1 if zoom is None else 2
    fig, axes = plt.subplots(rows, 2, figsize=(10, 3.2 * rows + 0.5), squeeze=False, layout="constrained")
    for j in range(2):
        for i in range(rows):
            ax = axes[i, j]
            ax.plot(result.t, result.disturbance[:, j], "k--", label=f"true $F_{j + 1}$")
            ax.plot(result.t, result.estimate[:, j], label=rf"estimate $\hat F_{j + 1}$")
            ax.set_xlabel("$t$ [s]")
            ax.set_ylabel(rf"disturbance torque $F_{j + 1}$, $\hat F_{j + 1}$ [N m]", fontsize=9)
        axes[0, j].set_title(f"link {j + 1}", fontsize=10)
        axes[0, j].legend(fontsize=8)
        if zoom is not None:
            _zoom_limits(axes[1, j], result.t, [result.disturbance[:, j], result.estimate[:, j]], zoom)
            axes[1, j].set_title(f"link {j + 1}, zoom: {zoom[0]:g} to {zoom[1]:g} s", fontsize=10)
    fig.suptitle(r"Adaptive backstepping: disturbance estimate $\hat F$ against the true $F$")
    return fig


def _log_scale(vals) -> bool:
    """A box panel's y axis is logarithmic only when all of its data is positive and spans more
    than a decade (max / min > 10); a narrower range reads better on a linear axis."""
    if not vals:
        return False
    lo, hi = min(float(np.min(v)) for v in vals), max(float(np.max(v)) for v in vals)
    return lo > 0 and hi / lo > 10.0


def boxes(data: dict, ylabel: str, diverged: dict | None = None):
    """Box plots of one metric: ``data = {scenario: [(controller, values (n,)), ...]}``, a panel per
    scenario, each run drawn as a point over its box (jittered sideways by a fixed seed:
    :data:`JITTER_SEED`) and each box's n (its finite runs) above it. Non-finite values are left
    out; a controller without a finite value gets no box but a note in its place ("all n runs
    diverged", else "no finite run"), and ``diverged = {scenario: {controller: (k, n)}}`` adds "k/n
    diverged" under a controller's name. A panel is on a log scale only when all of its data is
    positive and spans more than a decade (:func:`_log_scale`)."""
    n = max(len(data), 1)
    fig, axes = plt.subplots(1, n, figsize=(max(4.0, 3.2 * n), 4.3), squeeze=False, layout="constrained")
    for p, (ax, (scen, items)) in enumerate(zip(axes[0], data.items())):  # noqa: B905 (no data: one empty panel)
        vals = [np.asarray(v, dtype=float) for _, v in items]
        vals = [v[np.isfinite(v)] for v in vals]
        drawn = [i for i, v in enumerate(vals) if v.size]
        if drawn:
            ax.boxplot([vals[i] for i in drawn], positions=[i + 1 for i in drawn], showfliers=False, widths=0.5)
            rng = np.random.default_rng([JITTER_SEED, p])
            for i in drawn:
                x = i + 1 + rng.uniform(-0.14, 0.14, vals[i].size)
                ax.scatter(x, vals[i], s=14, color="C0", alpha=0.6, linewidths=0, zorder=3)
        labels, notes = [], []
        for c, _v in items:
            k = (diverged or {}).get(scen, {}).get(c)
            labels.append(f"{c}\n{k[0]}/{k[1]} diverged" if k and k[0] else c)
            notes.append(f"all {k[1]} runs diverged" if k and k[0] == k[1] else "no finite run")
        ax.set_xlim(0.5, len(items) + 0.5)
        ax.set_xticks(range(1, len(items) + 1), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(scen, fontsize=9)
        ax.set_yscale("log" if _log_scale([vals[i] for i in drawn]) else "linear")
        top = ax.secondary_xaxis("top")
        top.set_xticks(range(1, len(items) + 1), [f"n = {v.size}" for v in vals], fontsize=7)
        top.tick_params(length=0)
        for i, v in enumerate(vals):
            if not v.size:
                ax.text(i + 1, 0.5, notes[i], transform=ax.get_xaxis_transform(), ha="center", va="center",
                        rotation=90, fontsize=8, color="0.4")
    axes[0, 0].set_ylabel(ylabel)
    return fig


def cycle_overlay(results: dict, title: str):
    """The knee angle of each controller's run against the reference's; against percent of the gait
    cycle with the data's +-1 SD band when the reference is a gait cycle, else against time. A run
    that diverged is drawn up to where it stopped (its non-finite samples left out) and labelled so;
    the reference and the last cycle are taken from the longest run."""
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    any_r = max(results.values(), key=lambda r: len(r.t))  # the first of the longest: a completed run if any
    ref = any_r.scenario.reference
    pct = any_r.percent
    if pct is not None:
        T = ref.cycle_period
        last = any_r.t >= any_r.t[-1] - T  # the last full cycle
        x = pct
        cyc = getattr(ref, "cycle", None)
        c = cyc() if cyc is not None else None
        if c is not None and c.theta_sd is not None:
            knee = (c.theta[:, 0] - c.theta[:, 1]) * DEG
            sd = c.theta_sd[:, 1] * DEG
            ax.fill_between(c.percent, knee - sd, knee + sd, color="0.85", label=r"data $\pm$1 SD")
        ax.set_xlabel("gait cycle [%] (0 = heel strike)")
    else:
        last = np.ones_like(any_r.t, dtype=bool)
        x = any_r.t
        ax.set_xlabel("$t$ [s]")
    order = np.argsort(x[last])
    ref_knee = (any_r.q_ref[:, 0] - any_r.q_ref[:, 1]) * DEG
    ax.plot(x[last][order], ref_knee[last][order], "k--", lw=1.5, label="reference")
    for label, r in results.items():
        if not r.success:
            ft = getattr(r, "failure_time", None)
            label += f" (diverged at t = {ft:.3g} s)" if ft is not None and np.isfinite(ft) else " (diverged)"
        keep = last[: len(r.t)] if len(r.t) == len(last) else np.ones(len(r.t), bool)
        xs = (r.percent if r.percent is not None else r.t)[keep]
        o = np.argsort(xs)
        knee = ((r.q[:, 0] - r.q[:, 1]) * DEG)[keep][o]
        ax.plot(xs[o], np.where(np.isfinite(knee), knee, np.nan), lw=1, label=label)
    ax.set_ylabel(r"knee flexion $\theta_1 - \theta_2$ [deg]")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return fig
