"""``kneelab animate RESULT_DIR --out leg.gif``: the leg as a stick figure, the reference as a ghost.

Reads ``result.csv`` (block by block, keeping only the rows it draws: bounded memory for any
length of run) or ``result.npz`` (``--format npz``), and ``scenario.toml``, of a ``kneelab
simulate`` folder. Joint positions follow the paper's eq. (1): knee = L1 (sin theta1, cos theta1),
ankle = knee + L2 (sin theta2, cos theta2), with y up for ``gravity = "up"`` and down for
``"down"`` (the hanging leg is drawn hanging, above a floor at the leg's full length; the inverted
leg stands on the ground at its pivot). The axes' limits come from the link lengths, so the foot
never leaves the window.

Real time: a GIF shows each frame a whole number of 1/100 s, so a frame lasts
``round(100 / fps)`` hundredths (at least 2: viewers slow shorter frames down) and the frames are
that far apart in the motion too; an mp4 (``fmt="mp4"``, with ffmpeg) has exactly ``fps`` frames a
second. Either way N seconds of motion play in N seconds, the last frame included (within one
frame), unless the run needs more than ``max_frames`` frames: the motion is then sped up, and the
readout says so. Drawing blits: the static parts (axes, ground, legend) are drawn once, and each
frame redraws only the two legs and the readout (time, and the gait phase when the run has one).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ..errors import ConfigError

FPS = 25  #: default frames per second: 4/100 s a frame, exact in a GIF's 1/100 s units
MAX_GIF_FPS = 50  #: a GIF frame of under 2/100 s is slowed down by most viewers
MAX_FPS = 120  #: the most frames per second an mp4 is written with
OPTIONAL = ("phase",)  #: drawn when result.csv has them: the wearer's gait phase [cycles] (a speed_profile walk)
DPI = 100
SIZE = (5.0, 5.6)  #: [in] at DPI: 500 x 560 pixels, even sizes (an mp4's yuv420p needs them)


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


def frame_step(fps=None, fmt: str = "gif") -> float:
    """The time between two frames [s] as played: ``1 / fps`` for an mp4, and for a GIF that
    rounded to whole hundredths of a second (``fps`` 30 gives 0.03 s, 25 gives 0.04 s). A
    ConfigError names an ``fps`` out of range."""
    if fps is None:
        fps = FPS
    top = MAX_GIF_FPS if fmt == "gif" else MAX_FPS
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)) or not 1 <= float(fps) <= top:
        more = " (a GIF frame lasts at least 2/100 s; --format mp4 takes up to 120)" if fmt == "gif" else ""
        raise ConfigError(f"--fps {str(fps)[:40]} must be a number from 1 to {top}{more}")
    if fmt == "gif":
        return max(2, round(100.0 / float(fps))) / 100.0
    return 1.0 / float(fps)


def _frame_times(t0, t1, max_frames, step=None):
    """``(frame times, speed)``: every ``step * speed`` seconds of motion from ``t0`` (the first
    frame) up to ``t1``, ``speed`` = 1 unless that needs more than ``max_frames`` frames (then the
    frames are spread over the run and the motion plays ``speed`` times faster)."""
    step = frame_step() if step is None else step
    T = t1 - t0
    n = int(np.floor(T / step + 1e-9)) + 1
    speed = 1.0
    if n > max_frames:
        n = max(2, int(max_frames))
        speed = T / (step * (n - 1))
    return t0 + np.arange(n) * (step * speed), speed


def read_frames(csv_path, max_frames: int = 300, step=None):
    """``(ft, {column: values at the frames}, speed)``: the frame times (:func:`_frame_times`) and,
    for each of :data:`NEED` (and of :data:`OPTIONAL` that the file has), the value of the first
    row at or after each frame time, read from ``result.csv``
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
        names = NEED + tuple(c for c in OPTIONAL if c in head)
        cols = [head.index(c) for c in names]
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
        ft, speed = _frame_times(t0, t1, max_frames, step)
        picked = np.full((len(ft), len(names)), np.nan)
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
    return ft, {c: picked[:, i] for i, c in enumerate(names)}, speed


def read_npz_frames(result_dir, max_frames: int = 300, step=None):
    """:func:`read_frames` for a folder written by ``kneelab simulate --format npz``: the same frames
    and values, from its result.npz (:meth:`kneelab.Result.from_dir`)."""
    from ..result import Result

    r = Result.from_dir(result_dir, format="npz")
    t = r.t
    if len(t) < 2 or not (np.isfinite(t[0]) and np.isfinite(t[-1]) and t[-1] > t[0]):
        raise ConfigError(f"{Path(result_dir) / 'result.npz'}: its time column does not run forward over two rows "
                          "or more; give a folder written by 'kneelab simulate'")
    ft, speed = _frame_times(t[0], t[-1], max_frames, step)
    rows = np.minimum(np.searchsorted(t, ft), len(t) - 1)  # the first row at or after each frame time
    cols = {"t": t, "q1": r.q[:, 0], "q2": r.q[:, 1], "q1_ref": r.q_ref[:, 0], "q2_ref": r.q_ref[:, 1]}
    if r.phase is not None:
        cols["phase"] = r.phase
    return ft, {c: v[rows] for c, v in cols.items()}, speed


def load_run(result_dir, max_frames: int = 300, step=None):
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
    ft, col, speed = read_npz_frames(d, max_frames, step) if npz else read_frames(csv_path, max_frames, step)
    return ft, col, speed, L1, L2, gravity, sc.get("name", d.name)


def points(q1, q2, L1, L2, gravity):
    s = 1.0 if gravity == "up" else -1.0
    knee = np.stack([L1 * np.sin(q1), s * L1 * np.cos(q1)], axis=-1)
    ankle = knee + np.stack([L2 * np.sin(q2), s * L2 * np.cos(q2)], axis=-1)
    return knee, ankle


def limits(L1, L2, gravity):
    """``(xlim, ylim, ground y)`` from the link lengths alone: the foot, at most L1 + L2 from the
    pivot, stays inside whatever the angles; the ground is the floor under the hanging leg's
    straight foot, or the inverted leg's pivot level."""
    L = L1 + L2
    R = 1.12 * L
    ground = -L if gravity == "down" else 0.0
    lo = min(-R, ground - 0.08 * L)
    return (-R, R), (lo, R), ground


def _figure(L1, L2, gravity, name):
    from .figures import plt

    fig, ax = plt.subplots(figsize=SIZE, dpi=DPI)
    fig.subplots_adjust(left=0.16, right=0.97, bottom=0.16, top=0.93)
    (x0, x1), (y0, y1), ground = limits(L1, L2, gravity)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.axhline(ground, color="0.35", lw=2)
    ax.fill_between([x0, x1], [y0, y0], [ground, ground], color="0.9", zorder=0)
    ax.text(x1 - 0.02 * (x1 - x0), ground, "ground" if gravity == "up" else "floor", ha="right", va="top",
            fontsize=8, color="0.35")
    ax.plot([0], [0], "ks", ms=8, label="hip (pivot)")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    ax.set_title(f"{name}: thigh $L_1$ = {L1:g} m, shank $L_2$ = {L2:g} m", fontsize=9)
    ghost, = ax.plot([], [], "-o", color="0.7", lw=4, label="reference", animated=True)
    leg, = ax.plot([], [], "-o", color="C0", lw=3, label="leg", animated=True)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=3, fontsize=8, frameon=False)
    readout = ax.text(0.03, 0.97, "", transform=ax.transAxes, ha="left", va="top", fontsize=9, family="monospace",
                      animated=True)
    return fig, ax, ghost, leg, readout


def readout_text(t, speed=1.0, phase=None) -> str:
    """A frame's readout: the time of the motion, the speed-up if any, the gait phase if given."""
    text = f"t = {t:.2f} s" + (f"  ({speed:.2g}x speed)" if speed > 1.0 else "")
    if phase is not None and np.isfinite(phase):
        text += f"\nphase = {100 * phase:.1f} %"
    return text


def render_frames(ft, col, speed, L1, L2, gravity, name):
    """The frames as (H, W, 3) uint8 arrays, one at a time (a generator): the static figure drawn
    once, then per frame its background restored and only the legs and the readout drawn (blitting)."""
    from .figures import plt

    k_act, a_act = points(col["q1"], col["q2"], L1, L2, gravity)
    k_ref, a_ref = points(col["q1_ref"], col["q2_ref"], L1, L2, gravity)
    phase = col.get("phase")
    fig, ax, ghost, leg, readout = _figure(L1, L2, gravity, name)
    try:
        canvas = fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for i in range(len(ft)):
            canvas.restore_region(background)
            ghost.set_data([0, k_ref[i, 0], a_ref[i, 0]], [0, k_ref[i, 1], a_ref[i, 1]])
            leg.set_data([0, k_act[i, 0], a_act[i, 0]], [0, k_act[i, 1], a_act[i, 1]])
            readout.set_text(readout_text(ft[i], speed, None if phase is None else phase[i]))
            for artist in (ghost, leg, readout):
                ax.draw_artist(artist)
            yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
    finally:
        plt.close(fig)


MAX_FRAMES = 1000  #: animate's most frames: 40 s of motion at 25 fps before it is sped up


def animate(result_dir, out_path, max_frames: int = MAX_FRAMES, fps=None, fmt: str = "gif") -> int:
    """Write the GIF (or, ``fmt="mp4"``, the mp4: needs ffmpeg); returns the number of frames."""
    import os
    import tempfile

    if fmt not in ("gif", "mp4"):
        raise ConfigError(f"animation format {str(fmt)[:40]!r} is not gif or mp4; give --format gif or mp4")
    step = frame_step(fps, fmt)
    ffmpeg = _ffmpeg() if fmt == "mp4" else None
    ft, col, speed, L1, L2, gravity, name = load_run(result_dir, max_frames, step)
    n = len(ft)
    out_path = Path(out_path)
    fd, tmp = tempfile.mkstemp(prefix=".kneelab-tmp-", suffix=f".{fmt}", dir=out_path.parent if str(out_path.parent) else ".")
    os.close(fd)
    try:
        frames = render_frames(ft, col, speed, L1, L2, gravity, name)
        if fmt == "gif":
            _write_gif(tmp, frames, n, step)
        else:
            _write_mp4(ffmpeg, tmp, frames, 1.0 / step)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return n


def _write_gif(path, frames, n, step):
    """The frames as a looping GIF, each shown ``step`` seconds (a whole number of 1/100 s: the
    duration Pillow is given in ms is a multiple of 10, so its rounding to GIF units loses nothing).
    Every frame is counted before the file is finished: an interrupted drawing writes nothing whole."""
    from PIL import Image

    ms = int(round(step * 100)) * 10
    first = next(frames)
    palette = Image.fromarray(first).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    counted = [1]

    def rest():
        for f in frames:
            counted[0] += 1
            yield Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)

    palette.save(path, format="GIF", save_all=True, append_images=rest(), duration=ms, loop=0, optimize=False,
                 disposal=1)
    if counted[0] != n:
        raise RuntimeError(f"drew {counted[0]} frames of {n}")


def _ffmpeg() -> str:
    import shutil

    exe = shutil.which("ffmpeg")
    if exe is None:
        raise ConfigError("--format mp4 needs ffmpeg on the PATH, which is not there; install it (e.g. apt-get install ffmpeg) "
                          "or write a GIF")
    return exe


def _write_mp4(ffmpeg, path, frames, fps):
    """The frames piped to ffmpeg as raw RGB at exactly ``fps`` frames a second (H.264, yuv420p)."""
    import subprocess

    first = next(frames)
    h, w = first.shape[:2]
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:.10g}",
           "-i", "-", "-an", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(first.tobytes())
        for f in frames:
            proc.stdin.write(f.tobytes())
        proc.stdin.close()
        err = proc.stderr.read().decode("utf-8", "replace")
        if proc.wait() != 0:
            raise ConfigError(f"ffmpeg could not write the mp4: {(err.strip().splitlines() or ['no message'])[-1][:200]}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _umask() -> int:
    import os

    m = os.umask(0)
    os.umask(m)
    return m
