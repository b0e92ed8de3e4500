"""kneelab animate: a GIF of the stick figure at <= 30 frames per second of motion."""

from pathlib import Path

import numpy as np
from PIL import Image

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
    assert im.n_frames == 31  # 1 s at 30 frames per second, both ends included
    im.seek(0)
    a = np.asarray(im.convert("RGB"), dtype=int)
    im.seek(30)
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
