"""Figures from Results (compute first, plot here). Angles are shown in degrees; that is the
only place they are converted."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DEG = 180.0 / np.pi


def to_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def open_loop(up, down=None):
    """The paper's Fig. 3: positions and velocities of both links, open loop from 10 deg."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for j in range(2):
        axes[0, j].plot(up.t, up.q[:, j] * DEG, label='gravity="up" (paper)')
        axes[1, j].plot(up.t, up.qd[:, j] * DEG, label='gravity="up" (paper)')
        if down is not None:
            axes[0, j].plot(down.t, down.q[:, j] * DEG, "--", label='gravity="down" (hanging)')
            axes[1, j].plot(down.t, down.qd[:, j] * DEG, "--", label='gravity="down" (hanging)')
        axes[0, j].set_title(f"({'ab'[j]}) position, link {j + 1}")
        axes[1, j].set_title(f"({'cd'[j]}) velocity, link {j + 1}")
        axes[0, j].set_ylabel(f"theta{j + 1} [deg]")
        axes[1, j].set_ylabel(f"dtheta{j + 1}/dt [deg/s]")
        axes[1, j].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Open-loop response from theta1 = theta2 = 10 deg (tau = 0)")
    if not up.success:
        fig.text(0.5, 0.01, f"up: {up.message}", ha="center", fontsize=7)
    return fig


def torque(results: dict, joint: int, limit: float):
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for label, r in results.items():
        ax.plot(r.t, r.tau[:, joint], label=label)
    ax.axhline(limit, color="k", lw=0.5, ls=":")
    ax.axhline(-limit, color="k", lw=0.5, ls=":")
    finite = [v for r in results.values() for v in [r.tau[:, joint][np.isfinite(r.tau[:, joint])]] if v.size]
    if finite:  # a diverged run's non-finite samples would make the limits NaN
        lo, hi = min(float(v.min()) for v in finite), max(float(v.max()) for v in finite)
        pad = 0.1 * (hi - lo + 1e-9)
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"tau{joint + 1} [N m]")
    ax.set_title(f"Control torque, link {joint + 1} (saturation +-{limit:g} N m, outside the axes)")
    ax.legend()
    return fig


def tracking(results: dict, joint: int, what: str = "position"):
    """(a), (b), ... one column per controller: desired vs actual, and the error below."""
    n = len(results)
    fig, axes = plt.subplots(2, n, figsize=(5 * n, 5.5), sharex=True, squeeze=False)
    for c, (label, r) in enumerate(results.items()):
        if what == "position":
            act, des, unit = r.q[:, joint] * DEG, r.q_ref[:, joint] * DEG, "deg"
        else:
            act, des, unit = r.qd[:, joint] * DEG, r.qd_ref[:, joint] * DEG, "deg/s"
        axes[0, c].plot(r.t, des, "k--", lw=1, label="desired")
        axes[0, c].plot(r.t, act, lw=1, label="actual")
        axes[0, c].set_title(f"({'abcd'[c]}) {label}")
        axes[0, c].set_ylabel(f"{what} link {joint + 1} [{unit}]")
        axes[0, c].legend(fontsize=8)
        axes[1, c].plot(r.t, act - des)
        axes[1, c].set_ylabel(f"error [{unit}]")
        axes[1, c].set_xlabel("t [s]")
    fig.suptitle(f"{what.capitalize()} tracking, link {joint + 1}")
    return fig


def estimate(result):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for j in range(2):
        axes[j].plot(result.t, result.disturbance[:, j], "k--", label="true F")
        axes[j].plot(result.t, result.estimate[:, j], label="estimate F^")
        axes[j].set_title(f"Disturbance, link {j + 1}")
        axes[j].set_xlabel("t [s]")
        axes[j].set_ylabel("[N m]")
        axes[j].legend()
    fig.suptitle("Adaptive backstepping: disturbance estimate")
    return fig


def boxes(data: dict, ylabel: str, diverged: dict | None = None):
    """Box plots of one metric: ``data = {scenario: [(controller, values (n,)), ...]}``, a panel per
    scenario. Non-finite values are left out; a controller without a finite value gets no box but a
    note in its place ("all n runs diverged", else "no finite run"), and ``diverged = {scenario: {controller: (k, n)}}`` adds
    "k/n diverged" under a controller's name. A panel is on a log scale only when it has data and
    all of it is positive."""
    n = max(len(data), 1)
    fig, axes = plt.subplots(1, n, figsize=(max(4.0, 3.2 * n), 4), squeeze=False)
    for ax, (scen, items) in zip(axes[0], data.items()):  # noqa: B905 (no data: one empty panel)
        vals = [np.asarray(v, dtype=float) for _, v in items]
        vals = [v[np.isfinite(v)] for v in vals]
        drawn = [i for i, v in enumerate(vals) if v.size]
        if drawn:
            ax.boxplot([vals[i] for i in drawn], positions=[i + 1 for i in drawn], showfliers=True)
        labels, notes = [], []
        for c, _v in items:
            k = (diverged or {}).get(scen, {}).get(c)
            labels.append(f"{c}\n{k[0]}/{k[1]} diverged" if k and k[0] else c)
            notes.append(f"all {k[1]} runs diverged" if k and k[0] == k[1] else "no finite run")
        ax.set_xlim(0.5, len(items) + 0.5)
        ax.set_xticks(range(1, len(items) + 1), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(scen, fontsize=9)
        positive = bool(drawn) and all(float(np.min(vals[i])) > 0 for i in drawn)
        ax.set_yscale("log" if positive else "linear")
        for i, v in enumerate(vals):
            if not v.size:
                ax.text(i + 1, 0.5, notes[i], transform=ax.get_xaxis_transform(), ha="center", va="center",
                        rotation=90, fontsize=8, color="0.4")
    axes[0, 0].set_ylabel(ylabel)
    fig.tight_layout()
    return fig


def cycle_overlay(results: dict, title: str):
    """The knee angle of each controller's run against the reference's; against percent of the gait
    cycle with the data's +-1 SD band when the reference is a gait cycle, else against time. A run
    that diverged is drawn up to where it stopped (its non-finite samples left out) and labelled so;
    the reference and the last cycle are taken from the longest run."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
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
            ax.fill_between(c.percent, knee - sd, knee + sd, color="0.85", label="data +-1 SD")
        ax.set_xlabel("gait cycle [%] (0 = heel strike)")
    else:
        last = np.ones_like(any_r.t, dtype=bool)
        x = any_r.t
        ax.set_xlabel("t [s]")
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
    ax.set_ylabel("knee flexion theta1 - theta2 [deg]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return fig
