"""The gait data layer under the gait references (:mod:`kneelab.references.gait`, whose docstring
gives the mapping and the fit) and the speed-continuous model (:mod:`.gait_model`): the vendored
cycles, a user's csv cycle, the angle mapping, the periodic Fourier fit and its kernel."""


from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import ConfigError

DEG = math.pi / 180.0
MAX_HARMONICS = 20
#: the stride times [s] a gait cycle may be repeated at. 0.2 s is 5 strides a second, about twice an
#: elite sprinter's cadence (the vendored data span 0.67 .. 1.5 s); a shorter period makes the
#: fitted harmonics (up to 20 per stride) faster than any control rate and is a typo or a unit slip.
MIN_PERIOD, MAX_PERIOD = 0.2, 60.0
FIT_TOLERANCE_DEG = 0.5
DATASETS = ("schwartz2008", "gaitanalysistoolkit")
LEG_LENGTH = 0.302 + 0.332  #: [m] L1 + L2 of the paper's Table I: scales Schwartz's dimensionless stride times
SPEEDS = ("very-slow", "slow", "free", "fast", "very-fast")


@njit(cache=True, error_model="numpy")
def fourier_kernel(p, t):
    # p = period, H, then per joint: a0, a_1..a_H, b_1..b_H
    T = p[0]
    H = int(p[1])
    w = 2.0 * math.pi / T
    th = w * t
    c1 = math.cos(th)
    s1 = math.sin(th)
    i1 = 2
    i2 = 3 + 2 * H
    q1 = p[i1]
    q2 = p[i2]
    v1 = 0.0
    v2 = 0.0
    a1 = 0.0
    a2 = 0.0
    ck = 1.0
    sk = 0.0
    for k in range(1, H + 1):
        ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
        kw = k * w
        ca = p[i1 + k]
        sa = p[i1 + H + k]
        cb = p[i2 + k]
        sb = p[i2 + H + k]
        q1 += ca * ck + sa * sk
        q2 += cb * ck + sb * sk
        v1 += kw * (sa * ck - ca * sk)
        v2 += kw * (sb * ck - cb * sk)
        a1 -= kw * kw * (ca * ck + sa * sk)
        a2 -= kw * kw * (cb * ck + sb * sk)
    return q1, q2, v1, v2, a1, a2


def fit_fourier(percent, y, harmonics):
    """Least-squares coefficients [a0, a_1..a_H, b_1..b_H] of y(percent) (one cycle)."""
    phi = 2 * np.pi * np.asarray(percent) / 100.0
    cols = [np.ones_like(phi)] + [np.cos(k * phi) for k in range(1, harmonics + 1)] + \
           [np.sin(k * phi) for k in range(1, harmonics + 1)]
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return coef, A @ coef


@dataclass(frozen=True)
class Cycle:
    """One gait cycle: percent (n,), absolute angles theta (n, 2) [rad], their SD band (n, 2)
    [rad] or None, the knee moment (n,) [N m/kg] and its SD or None, the stride time [s] or None."""

    name: str
    percent: np.ndarray
    theta: np.ndarray
    theta_sd: np.ndarray | None
    knee_moment: np.ndarray | None
    knee_moment_sd: np.ndarray | None
    stride_time: float | None
    source: str


def _unique_cycle(percent, *cols):
    """Drop the 100 % sample when 0 % is also present (the same phase of a periodic cycle)."""
    percent = np.asarray(percent, dtype=float)
    keep = ~((percent >= 100.0) & np.any(percent <= 0.0))
    return (percent[keep],) + tuple(None if c is None else np.asarray(c)[keep] for c in cols)


def to_absolute(hip_deg, knee_deg, pelvis_tilt_deg=None) -> np.ndarray:
    """(n, 2) [theta1, theta2] in rad from hip and knee flexion (and pelvic tilt) in degrees."""
    hip = np.asarray(hip_deg, dtype=float)
    thigh = hip - (0.0 if pelvis_tilt_deg is None else np.asarray(pelvis_tilt_deg, dtype=float))
    return np.column_stack([thigh, thigh - np.asarray(knee_deg, dtype=float)]) * DEG


def _data_dir():
    return resources.files("kneelab").joinpath("data", "gait")


@lru_cache(maxsize=None)
def dataset_metadata() -> dict:
    try:
        return json.loads(_data_dir().joinpath("metadata.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("kneelab's gait data is missing from this installation (kneelab/data/gait); reinstall kneelab") from None


MAX_CELL_CHARS = 100  #: a number in a gait CSV is short; a longer cell is refused before it is parsed


def _read_columns(text: str, where: str, wanted=None) -> dict:
    """The numeric columns of a gait CSV by header name; with ``wanted``, only those columns are
    read (the others, text or numbers, are ignored, as docs/gait.md says)."""
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    try:
        rows = list(csv.reader(lines))
    except csv.Error as exc:  # e.g. a cell beyond the csv module's field size limit
        raise ConfigError(f"{where}: not a readable CSV file ({exc}); give a header row and one row of numbers per sample") from None
    if not rows:
        raise ConfigError(f"{where}: the file is empty; give a header row and one row per sample")
    head = [h.strip() for h in rows[0]]
    gait_header = "percent" in head
    keep = head if wanted is None else [h for h in head if h in wanted]
    for h in keep:
        if head.count(h) > 1:
            raise ConfigError(f"{where}: the header names column {h[:40]!r} {head.count(h)} times; name each column once")
    cols = {h: [] for h in keep}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(head):
            raise ConfigError(f"{where}: row {i} has {len(row)} values but the header has {len(head)} columns")
        for j, (h, v) in enumerate(zip(head, row)):
            if h not in cols:
                continue
            # a file whose header is not a gait CSV's (no 'percent' column) is not echoed: a mistyped
            # path must not print another file's content
            name = repr(h) if gait_header else str(j + 1)
            shown = f"{v.strip()[:20]!r} " if gait_header else ""
            if len(v) > MAX_CELL_CHARS:
                raise ConfigError(f"{where}: row {i}, column {name}: a cell of {len(v)} characters is not a number; "
                                  "below its header a gait CSV holds numbers only (docs/gait.md)")
            try:
                x = float(v)
            except ValueError:
                raise ConfigError(f"{where}: row {i}, column {name}: {shown}is not a number; below its header a gait CSV "
                                  "holds numbers only (docs/gait.md)") from None
            if not math.isfinite(x):
                raise ConfigError(f"{where}: row {i}, column {name}: {shown}is not finite; give a number")
            cols[h].append(x)
    return {h: np.array(v) for h, v in cols.items()}


@lru_cache(maxsize=None)
def dataset_cycle(dataset: str, speed: str = "free") -> Cycle:
    """The vendored cycle of ``dataset`` (and ``speed`` for schwartz2008)."""
    meta = dataset_metadata()
    if dataset == "schwartz2008":
        key = f"schwartz2008_{speed}"
    else:
        key = "gaitanalysistoolkit_trial"
    entry = meta["files"][key]
    text = _data_dir().joinpath(entry["file"]).read_text(encoding="utf-8")
    c = _read_columns(text, entry["file"])
    pelvis = c.get("pelvis_tilt_deg")
    pct, hip, knee, hip_sd, knee_sd, pel, km, kms = _unique_cycle(
        c["percent"], c["hip_deg"], c["knee_deg"], c.get("hip_sd_deg"), c.get("knee_sd_deg"), pelvis,
        c.get("knee_moment_Nm_per_kg"), c.get("knee_moment_sd_Nm_per_kg"))
    theta = to_absolute(hip, knee, pel)
    T = entry.get("stride_time_s")
    dimless = (entry.get("dimensionless") or {}).get("stride_time")
    if T is None and dimless is not None:
        # Schwartz 2008 gives the stride time only without dimension (Hof 1996: t* = t / sqrt(l/g));
        # we scale it to the paper's leg, l = L1 + L2 of Table I (docs/gait.md)
        T = float(dimless) * math.sqrt(LEG_LENGTH / 9.81)
    sd = None
    if hip_sd is not None and knee_sd is not None:
        # the band shown with each angle: the hip's SD for theta1, the knee's for the knee angle
        sd = np.column_stack([hip_sd, knee_sd]) * DEG
    return Cycle(key, pct, theta, sd, km, kms, T, entry.get("source", dataset))


def read_cycle_csv(path) -> Cycle:
    """A user's gait cycle: a CSV with columns ``percent, hip_deg, knee_deg`` (0-100, flexion
    positive, degrees). Every error names the file, the row and the column."""
    path = Path(path)
    where = str(path)
    try:
        exists = path.is_file()
    except (OSError, ValueError, RuntimeError):  # RuntimeError: a symlink loop, on some Pythons
        exists = False
    if not exists:
        raise ConfigError(f"reference.path = {where[:120]!r} is not a readable file; give a CSV file with columns percent, hip_deg, knee_deg")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Excel's "CSV UTF-8") is allowed
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot be read as UTF-8 text ({exc})") from None
    c = _read_columns(text, where, wanted=("percent", "hip_deg", "knee_deg"))
    for col in ("percent", "hip_deg", "knee_deg"):
        if col not in c:
            raise ConfigError(f"{where}: column {col!r} is missing; the header must have percent, hip_deg, knee_deg "
                              "(other columns are ignored)")
    pct = c["percent"]
    if len(pct) < 8:
        raise ConfigError(f"{where}: {len(pct)} rows is too few for a gait cycle; give at least 8 (e.g. every 2 %)")
    if pct[0] != 0.0 or pct[-1] != 100.0:
        row = 2 if pct[0] != 0.0 else len(pct) + 1
        raise ConfigError(f"{where}: row {row}, column 'percent': the cycle must run from 0 to 100 (got {pct[0]:g} .. {pct[-1]:g})")
    bad = np.nonzero(np.diff(pct) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 3
        raise ConfigError(f"{where}: row {i}, column 'percent': {pct[bad[0] + 1]:g} does not increase; percent must run 0 -> 100 monotonically")
    for col in ("hip_deg", "knee_deg"):
        v = c[col]
        big = np.nonzero(np.abs(v) > 180.0)[0]
        if big.size:
            raise ConfigError(f"{where}: row {int(big[0]) + 2}, column {col!r}: {v[big[0]]:g} deg is beyond +-180 deg")
        if np.all(np.abs(v) < np.pi) and np.ptp(v) > 0:
            raise ConfigError(
                f"{where}: column {col!r}: every value is within +-pi ({np.min(v):.3g} .. {np.max(v):.3g}): these look like radians; "
                "the column must be in degrees"
            )
    p2, hip, knee = _unique_cycle(pct, c["hip_deg"], c["knee_deg"])
    return Cycle(path.name, p2, to_absolute(hip, knee), None, None, None, None, where)


def choose_harmonics(cycle: Cycle, harmonics: int | None):
    """(H, coefficients (2, 1+2H), fit RMS [rad] (2,), max error [rad] (2,)) of the periodic fit."""
    n = len(cycle.percent)
    hmax = min(MAX_HARMONICS, (n - 1) // 2)
    candidates = [harmonics] if harmonics is not None else range(1, hmax + 1)
    for H in candidates:
        if H > hmax:
            raise ConfigError(f"reference.harmonics = {H} is too many for {n} samples; use at most {hmax}")
        coefs, errs = [], []
        for j in range(2):
            c, fit = fit_fourier(cycle.percent, cycle.theta[:, j], H)
            coefs.append(c)
            errs.append(fit - cycle.theta[:, j])
        err = np.array(errs)
        mx = np.max(np.abs(err), axis=1)
        if harmonics is not None or np.all(mx <= FIT_TOLERANCE_DEG * DEG):
            return H, np.array(coefs), np.sqrt(np.mean(err**2, axis=1)), mx
    return H, np.array(coefs), np.sqrt(np.mean(err**2, axis=1)), mx


