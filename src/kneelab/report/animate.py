"""``kneelab animate RESULT_DIR --out leg.gif``: the leg as a stick figure, the reference as a ghost.

Reads ``result.csv`` (block by block, keeping only the rows it draws: bounded memory for any
length of run) or ``result.npz`` (``--format npz``), and ``scenario.toml``, of a ``kneelab
simulate`` folder. Joint positions follow the paper's eq. (1): knee = L1 (sin theta1, cos theta1),
ankle = knee + L2 (sin theta2, cos theta2), with y up for ``gravity = "up"`` and down for
``"down"`` (the hanging leg is drawn hanging). At most 30 frames per second of motion, and at most
``max_frames`` frames (the motion is then sped up, and the title says so).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ..errors import ConfigError

FPS = 30


NEED = ("t", "q1", "q2", "q1_ref", "q2_ref")  #: the columns a frame draws
BLOCK_BYTES = 4 * 2**20  #: result.csv is read in blocks of about this much text (bounded memory)


def _not_a_result(path, why):
    return ConfigError(f"{path}: not a kneelab result.csv ({why}); give a folder written by 'kneelab simulate'")


def _parse(lines, path, width):
    """The rows of ``lines`` (lines of CSV text, bytes) as an (n, width) float array, or a ConfigError."""
    import warnings

    try:
        text = b"".join(lines).decode("utf-8")
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a numpy warning is a bad file, said in the one line
            data = np.loadtxt(text.splitlines(), delimiter=",", ndmin=2)
    except UnicodeDecodeError:
        raise _not_a_result(path, "not UTF-8 text") from None
    except (ValueError, UserWarning) as exc:
        why = (str(exc).splitlines() or [type(exc).__name__])[0].split(";")[0][:120]
        raise _not_a_result(path, f"its rows are not all {width} numbers: {why}") from None
    if data.shape[1] != width:
        raise _not_a_result(path, f"its rows have {data.shape[1]} values where the header names {width}")
    return data


def _last_line(fh, size) -> bytes:
    back = min(size, 1 << 16)
    fh.seek(size - back)
    tail = fh.read(back).rstrip(b"\r\n")
    return tail.rsplit(b"\n", 1)[-1]


def _frame_times(t0, t1, max_frames):
    T = t1 - t0
    n = int(min(max_frames, max(2, np.floor(T * FPS) + 1)))
    speed = max(1.0, (T * FPS + 1) / max_frames)
    return np.linspace(t0, t1, n), speed


def read_frames(csv_path, max_frames: int = 300):
    """``(ft, {column: values at the frames}, speed)``: the frame times and, for each of
    :data:`NEED`, the value of the first row at or after each frame time, read from ``result.csv``
    block by block (about :data:`BLOCK_BYTES` of text at a time), so that the memory is bounded
    whatever the length of the run, and a Ctrl-C is acted on between two blocks."""
    csv_path = Path(csv_path)
    with open(csv_path, "rb") as fh:
        size = fh.seek(0, 2)
        fh.seek(0)
        try:
            head = fh.readline().decode("utf-8").strip().split(",")
        except UnicodeDecodeError:
            raise _not_a_result(csv_path, "not UTF-8 text") from None
        if size == 0 or head == [""]:
            raise _not_a_result(csv_path, "it is empty")
        missing = [c for c in NEED if c not in head]
        if missing:
            raise _not_a_result(csv_path, f"its header has no {', '.join(missing)}")
        cols = [head.index(c) for c in NEED]
        start = fh.tell()
        first = fh.readline()
        if not first.strip():
            raise _not_a_result(csv_path, "it has a header and no rows; a run has at least two")
        last = _last_line(fh, size).split(b",")
        if len(last) != len(head):
            raise _not_a_result(csv_path, f"its last row has {len(last)} values, the header names {len(head)}")
        try:
            t0 = float(first.split(b",")[cols[0]])
            t1 = float(last[cols[0]])
        except (ValueError, IndexError):
            raise _not_a_result(csv_path, "its first or last row is not numbers") from None
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
            raise _not_a_result(csv_path, "its time column does not run forward over two rows or more")
        ft, speed = _frame_times(t0, t1, max_frames)
        picked = np.full((len(ft), len(NEED)), np.nan)
        j = 0  # the next frame to find
        last_row = None
        fh.seek(start)
        while True:
            lines = fh.readlines(BLOCK_BYTES)
            if not lines:
                break
            block = _parse(lines, csv_path, len(head))
            if not len(block):
                continue
            t = block[:, cols[0]]
            if (last_row is not None and t[0] < last_row[0]) or np.any(np.diff(t) < 0):
                raise _not_a_result(csv_path, "its time column goes backwards")
            k = j + int(np.searchsorted(ft[j:], t[-1], side="right"))  # the frames whose first row is in this block
            if k > j:
                picked[j:k] = block[np.searchsorted(t, ft[j:k])][:, cols]
                j = k
            last_row = block[-1, cols]
        if last_row is None:
            raise _not_a_result(csv_path, "it has a header and no rows; a run has at least two")
        picked[j:] = last_row  # frame times past the last row (none, unless the file changed): the end of the run
    return ft, {c: picked[:, i] for i, c in enumerate(NEED)}, speed


def read_npz_frames(result_dir, max_frames: int = 300):
    """:func:`read_frames` for a folder written by ``kneelab simulate --format npz``: the same frames
    and values, from its result.npz (:meth:`kneelab.Result.from_dir`)."""
    from ..result import Result

    r = Result.from_dir(result_dir, format="npz")
    t = r.t
    if len(t) < 2 or not (np.isfinite(t[0]) and np.isfinite(t[-1]) and t[-1] > t[0]):
        raise ConfigError(f"{Path(result_dir) / 'result.npz'}: its time column does not run forward over two rows "
                          "or more; give a folder written by 'kneelab simulate'")
    ft, speed = _frame_times(t[0], t[-1], max_frames)
    rows = np.minimum(np.searchsorted(t, ft), len(t) - 1)  # the first row at or after each frame time
    cols = {"t": t, "q1": r.q[:, 0], "q2": r.q[:, 1], "q1_ref": r.q_ref[:, 0], "q2_ref": r.q_ref[:, 1]}
    return ft, {c: cols[c][rows] for c in NEED}, speed


def load_run(result_dir, max_frames: int = 300):
    """``(ft, columns at the frames, speed, L1, L2, gravity, name)`` of a ``kneelab simulate``
    folder (:func:`read_frames` for ``result.csv``, :func:`read_npz_frames` for a folder with
    ``result.npz`` alone)."""
    d = Path(result_dir)
    csv_path, sc_path = d / "result.csv", d / "scenario.toml"
    npz = not csv_path.is_file() and (d / "result.npz").is_file()  # written with --format npz
    for p in ((d / "result.npz") if npz else csv_path, sc_path):
        if not p.is_file():
            raise ConfigError(f"{str(d)!r} has no {p.name}: give a folder written by 'kneelab simulate'")
    try:
        sc = tomllib.loads(sc_path.read_text(encoding="utf-8"))
        model = sc["model"]
        L1, L2, gravity = float(model["L1"]), float(model["L2"]), model["gravity"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError, UnicodeDecodeError):
        raise ConfigError(f"{sc_path}: not a resolved kneelab scenario (needs [model] L1, L2, gravity)") from None
    ft, col, speed = read_npz_frames(d, max_frames) if npz else read_frames(csv_path, max_frames)
    return ft, col, speed, L1, L2, gravity, sc.get("name", d.name)


def points(q1, q2, L1, L2, gravity):
    s = 1.0 if gravity == "up" else -1.0
    knee = np.stack([L1 * np.sin(q1), s * L1 * np.cos(q1)], axis=-1)
    ankle = knee + np.stack([L2 * np.sin(q2), s * L2 * np.cos(q2)], axis=-1)
    return knee, ankle


def animate(result_dir, out_path, max_frames: int = 300) -> int:
    """Write the GIF; returns the number of frames."""
    from matplotlib import animation

    from .figures import plt

    ft, col, speed, L1, L2, gravity, name = load_run(result_dir, max_frames)
    n = len(ft)
    k_act, a_act = points(col["q1"], col["q2"], L1, L2, gravity)
    k_ref, a_ref = points(col["q1_ref"], col["q2_ref"], L1, L2, gravity)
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
        anim.save(tmp, writer=_writer(animation.PillowWriter, n))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, out_path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return n


def _writer(base, n):
    """A Pillow GIF writer that writes the file only once all ``n`` frames are drawn. matplotlib's
    ``saving()`` calls ``finish()`` in a ``finally``: on a Ctrl-C it would write the frames drawn so
    far (seconds of work), or, before the first, fail with an IndexError that hides the interrupt."""

    class Whole(base):
        grabbed = 0

        def grab_frame(self, **kw):
            super().grab_frame(**kw)
            self.grabbed += 1

        def finish(self):
            if self.grabbed == n:
                super().finish()

    return Whole(fps=FPS)


def _umask() -> int:
    import os

    m = os.umask(0)
    os.umask(m)
    return m
