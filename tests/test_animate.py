"""kneelab animate: a GIF (or an mp4) of the stick figure that plays at real time, with the foot
always inside the window, a ground, labels and a time (and phase) readout."""

from pathlib import Path

import numpy as np
from PIL import Image

import shutil

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kneelab.cli import main
from kneelab.report.animate import points

ROOT = Path(__file__).resolve().parents[1]


def test_points_follow_eq_1():
    knee, ankle = points(np.array([0.3]), np.array([-0.2]), 0.302, 0.332, "up")
    np.testing.assert_allclose(knee[0], [0.302 * np.sin(0.3), 0.302 * np.cos(0.3)])
    np.testing.assert_allclose(ankle[0] - knee[0], [0.332 * np.sin(-0.2), 0.332 * np.cos(-0.2)])
    k_down, _ = points(np.array([0.3]), np.array([-0.2]), 0.302, 0.332, "down")
    assert k_down[0, 1] < 0 < knee[0, 1]  # the hanging leg is drawn hanging


def test_animate_a_run(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text((ROOT / "examples" / "scenarios" / "paper-bc.toml").read_text().replace("duration = 10.0", "duration = 1.0"))
    assert main(["simulate", str(sc), "--out", str(tmp_path / "run")]) == 0
    assert main(["animate", str(tmp_path / "run"), "--out", str(tmp_path / "leg.gif")]) == 0
    im = Image.open(tmp_path / "leg.gif")
    assert im.n_frames == 26  # 1 s at 25 frames per second, both ends included
    assert _durations(tmp_path / "leg.gif") == [40] * 26  # ms: 4/100 s each, exact in the GIF's units
    im.seek(0)
    a = np.asarray(im.convert("RGB"), dtype=int)
    im.seek(25)
    b = np.asarray(im.convert("RGB"), dtype=int)
    assert np.abs(a - b).sum() > 0  # the leg moved
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".kneelab-tmp-")]


def test_animate_refuses_what_is_not_a_run(tmp_path, capsys):
    assert main(["animate", str(tmp_path), "--out", str(tmp_path / "leg.gif")]) == 2
    assert "result.csv" in capsys.readouterr().err
    assert main(["animate", str(tmp_path), "--out", str(tmp_path / "leg.png")]) == 2
    assert not (tmp_path / "leg.gif").exists()


def test_animate_reads_a_npz_run_as_it_reads_the_csv(tmp_path, capsys):
    """kneelab simulate --format npz: the same frames, bit for bit, as from result.csv, and the same GIF."""
    from kneelab.report.animate import load_run

    sc = tmp_path / "s.toml"
    sc.write_text((ROOT / "examples" / "scenarios" / "paper-bc.toml").read_text().replace("duration = 10.0", "duration = 1.0"))
    for fmt in ("csv", "npz"):
        assert main(["simulate", str(sc), "--out", str(tmp_path / fmt), "--format", fmt, "--quiet"]) == 0
    (ft_c, col_c, *rest_c), (ft_n, col_n, *rest_n) = load_run(tmp_path / "csv"), load_run(tmp_path / "npz")
    assert np.array_equal(ft_c, ft_n) and rest_c == rest_n
    assert all(np.array_equal(col_c[k], col_n[k]) for k in col_c)
    for fmt in ("csv", "npz"):
        assert main(["animate", str(tmp_path / fmt), "--out", str(tmp_path / f"{fmt}.gif")]) == 0
    assert (tmp_path / "csv.gif").read_bytes() == (tmp_path / "npz.gif").read_bytes()


def _durations(path) -> list[int]:
    im = Image.open(path)
    out = []
    for i in range(im.n_frames):
        im.seek(i)
        out.append(im.info["duration"])
    return out


@pytest.fixture(scope="module")
def run9(tmp_path_factory):
    """A 9 s run of the paper's BC (the issue's 9 s of motion)."""
    d = tmp_path_factory.mktemp("run9")
    sc = d / "s.toml"
    sc.write_text((ROOT / "examples" / "scenarios" / "paper-bc.toml").read_text().replace("duration = 10.0", "duration = 9.0"))
    assert main(["simulate", str(sc), "--out", str(d / "run"), "--quiet"]) == 0
    return d / "run"


@pytest.mark.parametrize("fps", [None, 30, 50, 7])
def test_the_gif_plays_the_motion_at_real_time(run9, tmp_path, fps):
    """9 s of motion take 9 s (within one frame), whatever --fps: a frame lasts whole 1/100 s and
    the frames are that far apart in the motion (30 fps: 3/100 s; not 33 ms rounded down to 30)."""
    from kneelab.report.animate import frame_step

    args = ["animate", str(run9), "--out", str(tmp_path / "leg.gif")] + ([] if fps is None else ["--fps", str(fps)])
    assert main(args) == 0
    d = _durations(tmp_path / "leg.gif")
    frame = frame_step(fps)
    assert len(set(d)) == 1 and d[0] == round(frame * 1000) and d[0] % 10 == 0
    assert 9.0 <= sum(d) / 1000 <= 9.0 + frame + 1e-9
    assert len(d) == int(round(9.0 / frame)) + 1


def test_fps_out_of_range_is_refused(run9, tmp_path, capsys):
    assert main(["animate", str(run9), "--out", str(tmp_path / "leg.gif"), "--fps", "80"]) == 2
    assert "--fps 80" in capsys.readouterr().err and not (tmp_path / "leg.gif").exists()
    with pytest.raises(SystemExit) as exc:  # argparse's usage error: exit 2, one line
        main(["animate", str(run9), "--out", str(tmp_path / "leg.gif"), "--fps", "fast"])
    assert exc.value.code == 2 and "--fps 'fast' is not a number" in capsys.readouterr().err


def test_a_long_run_is_sped_up_and_still_ends_on_time(tmp_path):
    from kneelab.report.animate import _frame_times

    ft, speed = _frame_times(0.0, 100.0, 300, 0.04)
    assert len(ft) == 300 and ft[0] == 0.0 and ft[-1] == pytest.approx(100.0) and speed == pytest.approx(100 / (299 * 0.04))
    ft, speed = _frame_times(0.0, 9.0, 300, 0.04)
    assert speed == 1.0 and len(ft) == 226 and np.allclose(np.diff(ft), 0.04)


@settings(max_examples=300, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(0.05, 2.0), st.floats(0.05, 2.0), st.sampled_from(["up", "down"]))
def test_the_foot_never_leaves_the_window(q1, q2, L1, L2, gravity):
    from kneelab.report.animate import limits

    (x0, x1), (y0, y1), ground = limits(L1, L2, gravity)
    knee, ankle = points(np.array([q1]), np.array([q2]), L1, L2, gravity)
    for p in (knee[0], ankle[0]):
        assert x0 < p[0] < x1 and y0 < p[1] < y1
    assert y0 < ground < y1


def test_every_frame_of_a_run_has_its_foot_inside_the_axes_and_a_readout(run9):
    from matplotlib.text import Text

    from kneelab.report import animate

    ft, col, speed, L1, L2, gravity, name = animate.load_run(run9)
    fig, ax, ghost, leg, readout = animate._figure(L1, L2, gravity, name)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    for q1, q2 in ((col["q1"], col["q2"]), (col["q1_ref"], col["q2_ref"])):
        _knee, ankle = points(q1, q2, L1, L2, gravity)
        assert np.all((x0 < ankle[:, 0]) & (ankle[:, 0] < x1) & (y0 < ankle[:, 1]) & (ankle[:, 1] < y1))
    texts = [t.get_text() for t in fig.findobj(Text)]
    assert ax.get_xlabel() == "$x$ [m]" and ax.get_ylabel() == "$y$ [m]" and "ground" in texts
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["hip (pivot)", "reference", "leg"]
    assert readout.get_animated() and leg.get_animated() and ghost.get_animated()  # blitted, not redrawn
    frames = list(animate.render_frames(ft[:3], {k: v[:3] for k, v in col.items()}, speed, L1, L2, gravity, name))
    assert len(frames) == 3 and frames[0].shape == (560, 500, 3) and not np.array_equal(frames[0], frames[1])


def test_the_readout_gives_the_phase_when_the_run_has_one(tmp_path):
    from kneelab.report import animate

    d = tmp_path / "run"
    d.mkdir()
    t = np.arange(0, 1.001, 0.001)
    data = np.column_stack([t, 0.1 * np.sin(t), 0 * t, 0 * t, 0 * t, 0.1 * np.sin(t), 0 * t, 0 * t, 0 * t, (t / 1.1) % 1, 0 * t + 1.2])
    with open(d / "result.csv", "w") as fh:
        fh.write("t,q1,q2,qd1,qd2,q1_ref,q2_ref,tau1,tau2,phase,speed\n")
        np.savetxt(fh, data, delimiter=",", fmt="%.17g")
    (d / "scenario.toml").write_text("name = 'walk'\n[model]\nL1 = 0.302\nL2 = 0.332\ngravity = 'down'\n")
    ft, col, *_ = animate.load_run(d)
    np.testing.assert_allclose(col["phase"], (ft / 1.1) % 1, atol=1e-12)
    assert animate.readout_text(0.5, 1.0, 0.25) == "t = 0.50 s\nphase = 25.0 %"
    assert animate.readout_text(0.5, 2.0, None) == "t = 0.50 s  (2x speed)"
    assert main(["animate", str(d), "--out", str(tmp_path / "walk.gif")]) == 0


def test_mp4_is_refused_without_ffmpeg_and_written_with_it(run9, tmp_path, capsys):
    out = tmp_path / "leg.mp4"
    if shutil.which("ffmpeg") is None:
        assert main(["animate", str(run9), "--out", str(out), "--format", "mp4"]) == 2
        assert "ffmpeg" in capsys.readouterr().err and not out.exists()
        pytest.skip("no ffmpeg on the PATH: the mp4 itself is not tested here")
    assert main(["animate", str(run9), "--out", str(out), "--format", "mp4", "--fps", "30"]) == 0
    import subprocess

    probe = shutil.which("ffprobe")
    assert out.read_bytes()[4:8] == b"ftyp"
    if probe:
        dur = float(subprocess.run([probe, "-v", "error", "-show_entries", "format=duration", "-of", "csv=p=0", str(out)],
                                   capture_output=True, text=True, check=True).stdout)
        assert 9.0 <= dur <= 9.0 + 1 / 30 + 1e-3


def test_the_out_suffix_follows_the_format(run9, tmp_path, capsys):
    assert main(["animate", str(run9), "--out", str(tmp_path / "leg.gif"), "--format", "mp4"]) == 2
    assert "must end in .mp4" in capsys.readouterr().err
