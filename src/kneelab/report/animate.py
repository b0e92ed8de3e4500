"""``kneelab animate RESULT_DIR --out leg.gif``: the leg as a stick figure, the reference as a ghost.

Reads ``result.csv`` and ``scenario.toml`` of a ``kneelab simulate`` folder. Joint positions follow
the paper's eq. (1): knee = L1 (sin theta1, cos theta1), ankle = knee + L2 (sin theta2, cos theta2),
with y up for ``gravity = "up"`` and down for ``"down"`` (the hanging leg is drawn hanging). At most
30 frames per second of motion, and at most ``max_frames`` frames (the motion is then sped up, and
the title says so).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ..errors import ConfigError

FPS = 30


def load_run(result_dir):
    d = Path(result_dir)
    csv_path, sc_path = d / "result.csv", d / "scenario.toml"
    for p in (csv_path, sc_path):
        if not p.is_file():
            raise ConfigError(f"{str(d)!r} has no {p.name}: give a folder written by 'kneelab simulate'")
    try:
        head = csv_path.read_text(encoding="utf-8").split("\n", 1)[0].split(",")
        data = np.loadtxt(csv_path, delimiter=",", skiprows=1, ndmin=2)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{csv_path}: not a kneelab result.csv ({exc})") from None
    need = ("t", "q1", "q2", "q1_ref", "q2_ref")
    if any(c not in head for c in need) or data.shape[1] != len(head) or len(data) < 2:
        raise ConfigError(f"{csv_path}: not a kneelab result.csv (needs the columns {', '.join(need)} and two rows)")
    col = {h: data[:, i] for i, h in enumerate(head)}
    try:
        sc = tomllib.loads(sc_path.read_text(encoding="utf-8"))
        model = sc["model"]
        L1, L2, gravity = float(model["L1"]), float(model["L2"]), model["gravity"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError, UnicodeDecodeError):
        raise ConfigError(f"{sc_path}: not a resolved kneelab scenario (needs [model] L1, L2, gravity)") from None
    return col, L1, L2, gravity, sc.get("name", d.name)


def points(q1, q2, L1, L2, gravity):
    s = 1.0 if gravity == "up" else -1.0
    knee = np.stack([L1 * np.sin(q1), s * L1 * np.cos(q1)], axis=-1)
    ankle = knee + np.stack([L2 * np.sin(q2), s * L2 * np.cos(q2)], axis=-1)
    return knee, ankle


def animate(result_dir, out_path, max_frames: int = 300) -> int:
    """Write the GIF; returns the number of frames."""
    from matplotlib import animation

    from .figures import plt

    col, L1, L2, gravity, name = load_run(result_dir)
    t = col["t"]
    T = t[-1] - t[0]
    n = int(min(max_frames, max(2, np.floor(T * FPS) + 1)))
    speed = max(1.0, (T * FPS + 1) / max_frames)
    ft = np.linspace(t[0], t[-1], n)
    idx = np.searchsorted(t, ft).clip(0, len(t) - 1)
    k_act, a_act = points(col["q1"][idx], col["q2"][idx], L1, L2, gravity)
    k_ref, a_ref = points(col["q1_ref"][idx], col["q2_ref"][idx], L1, L2, gravity)
    fig, ax = plt.subplots(figsize=(4.5, 5))
    R = 1.1 * (L1 + L2)
    ax.set_xlim(-R, R)
    ax.set_ylim(-R, R)
    ax.set_aspect("equal")
    ax.plot([0], [0], "ks", ms=8)
    ghost, = ax.plot([], [], "-o", color="0.75", lw=4, label="reference")
    leg, = ax.plot([], [], "-o", color="C0", lw=3, label="leg")
    ax.legend(loc="upper right", fontsize=8)
    label = ax.set_title("")

    def frame(i):
        ghost.set_data([0, k_ref[i, 0], a_ref[i, 0]], [0, k_ref[i, 1], a_ref[i, 1]])
        leg.set_data([0, k_act[i, 0], a_act[i, 0]], [0, k_act[i, 1], a_act[i, 1]])
        label.set_text(f"{name}: t = {ft[i]:.2f} s" + (f" ({speed:.1f}x)" if speed > 1.0 else ""))
        return ghost, leg, label

    anim = animation.FuncAnimation(fig, frame, frames=n, blit=False)
    out_path = Path(out_path)
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".kneelab-tmp-", suffix=".gif", dir=out_path.parent if str(out_path.parent) else ".")
    os.close(fd)
    try:
        anim.save(tmp, writer=animation.PillowWriter(fps=FPS))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, out_path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return n


def _umask() -> int:
    import os

    m = os.umask(0)
    os.umask(m)
    return m
