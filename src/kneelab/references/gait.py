"""Human gait references: one gait cycle of hip and knee angles, turned into the model's absolute
link angles and fitted by a periodic Fourier series with analytic first and second derivatives.

Mapping (``docs/gait.md``): with hip flexion ``h`` (thigh relative to the pelvis, flexion
positive), pelvic tilt ``p`` (anterior positive; zero when a dataset has none) and knee flexion
``k`` (flexion positive), all in degrees at this edge and converted once to rad,

    theta1 = h - p          (the thigh from the vertical, forward positive)
    theta2 = theta1 - k     (the shank from the vertical: knee flexion swings it back)

for both gravity conventions: with ``gravity = "down"`` these are angles from the downward
vertical (a hanging, walking leg); with the paper's ``"up"`` the same numbers are tracked by the
paper's inverted model. t = 0 is heel strike (0 % of the cycle) and the reference repeats every
``period`` seconds.

The fit: ``theta(t) = a0 + sum_k a_k cos(k w t) + b_k sin(k w t)``, ``w = 2 pi / period``, least
squares on the cycle's samples; ``harmonics`` defaults to the smallest number whose fit is within
0.5 deg of every sample of both angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..schema import REQUIRED, Choice, Integer, Real, Text, param, register
from . import Reference
from .gait_data import (  # noqa: F401  (the data layer, re-exported: kneelab.references.gait.dataset_cycle, ...)
    DATASETS, DEG, FIT_TOLERANCE_DEG, LEG_LENGTH, MAX_CELL_CHARS, MAX_HARMONICS, MAX_PERIOD, MIN_PERIOD, SPEEDS, Cycle,
    choose_harmonics, dataset_cycle, dataset_metadata, fit_fourier, fourier_kernel, read_cycle_csv, to_absolute)
from .gait_model import fit_gait_model
from .walk import check_profile, mean_speed, pack_profile, profile_kernel, profile_truth


class _CycleReference(Reference):
    """Shared by the gait and csv references: the fit, its report and the kernel."""

    kernel = fourier_kernel

    def cycle(self) -> Cycle:  # pragma: no cover - overridden
        raise ConfigError("abstract")

    def _fit(self):
        fit = self.__dict__.get("_fit_cache")
        if fit is None:
            fit = choose_harmonics(self.cycle(), self.harmonics)
            object.__setattr__(self, "_fit_cache", fit)
        return fit

    def pack(self):
        H, coefs, _, _ = self._fit()
        return np.concatenate([[self.period, float(H)], coefs[0], coefs[1]]).astype(np.float64)

    @property
    def cycle_period(self) -> float:
        return float(self.period)

    def report(self) -> dict:
        H, _, rms, mx = self._fit()
        return {"harmonics": int(H), "fit_rms_deg": (rms / DEG).tolist(), "fit_max_deg": (mx / DEG).tolist(),
                "period_s": float(self.period), "data": self.cycle().source}


@dataclass(frozen=True)
class SpeedProfileSpec(Text):
    """``[[t0, v0], [t1, v1], ...]``: times [s] increasing, speeds in m/s or named (kneelab.references.walk);
    like :class:`~kneelab.schema.Text`, it packs no floats and cannot vary per run."""

    def check(self, value, key):
        return check_profile(value, key)

    def encode(self, value):
        return []

    def to_toml(self, value):
        return [[t, v] for t, v in value]

    def describe(self):
        return 'a list of [t, v] pairs (t in s, increasing; v in m/s or a named speed)'


@register("reference", "gait")
@dataclass(frozen=True, eq=False)
class Gait(_CycleReference):
    """A human gait cycle from vendored normative data (docs/gait.md), repeated every period, or a walk whose speed changes.

    With ``speed_profile``, the speed-continuous gait model at the walk's true phase and speed
    (:mod:`kneelab.references.walk`, docs/phase.md)."""

    dataset: str = param("schwartz2008", Choice(options=DATASETS), '"schwartz2008" (five speeds) or "gaitanalysistoolkit" (one adult)')
    speed: str = param("free", Choice(options=SPEEDS), "speed class of schwartz2008")
    period: float | None = param(None, Real(unit="s", low=MIN_PERIOD, high=MAX_PERIOD, optional=True), "stride time (default: the dataset's)")
    harmonics: int | None = param(None, Integer(low=1, high=MAX_HARMONICS, optional=True), "Fourier harmonics (default: the fewest within 0.5 deg)")
    speed_profile: tuple | None = param(None, SpeedProfileSpec(unit="s, m/s"),
                                        "a walk whose speed changes: [[t0, v0], [t1, v1], ...], linear between points, held "
                                        "beyond; v in m/s or a named speed (docs/phase.md); replaces speed and period")
    stride_variability: float = param(0.0, Real(nonnegative=True, high=0.3),
                                      "with speed_profile: each stride's time varies by this fraction (SD, normal, clipped at 3 SD)")
    seed: int = param(0, Integer(low=0, high=2**63 - 1), "with speed_profile: seeds the stride variability")

    def validate(self):
        if self.speed_profile is not None:
            if self.dataset != "schwartz2008":
                raise ConfigError(f"reference.speed_profile needs dataset 'schwartz2008' (the speed-continuous gait model), "
                                  f"not {self.dataset!r}; remove dataset or speed_profile")
            for key in ("period", "harmonics"):
                if getattr(self, key) is not None:
                    raise ConfigError(f"reference.{key} does not apply with speed_profile (the gait model sets the stride "
                                      f"time and the harmonics); remove {key}")
            return
        for key, default in (("stride_variability", 0.0), ("seed", 0)):
            if getattr(self, key) != default:
                raise ConfigError(f"reference.{key} applies with speed_profile only; remove it or give a speed_profile")
        if self.dataset != "schwartz2008" and self.speed != "free":
            raise ConfigError(f"reference.speed = {self.speed!r} applies to dataset 'schwartz2008' only; remove it")
        if self.period is None:
            T = self.cycle().stride_time
            if T is None:
                raise ConfigError(f"reference.period: the dataset {self.dataset!r} has no stride time; give period in s")
            object.__setattr__(self, "period", float(T))
        choose = self._fit  # fail early on a bad harmonics value
        choose()

    def cycle(self) -> Cycle:
        return dataset_cycle(self.dataset, self.speed)

    # -- a walk whose speed changes (speed_profile) -----------------------------------------
    def pack(self):
        if self.speed_profile is None:
            return super().pack()
        p = self.__dict__.get("_profile_pack")
        if p is None:
            p = pack_profile(self.speed_profile, self.stride_variability, self.seed)
            p.setflags(write=False)
            object.__setattr__(self, "_profile_pack", p)
        return p

    @property
    def cycle_period(self):
        """The stride time [s] of a fixed cycle; None for a speed profile (its strides vary)."""
        return None if self.speed_profile is not None else float(self.period)

    def truth(self, t):
        """The wearer's true phase [cycles, 0 = heel strike, wrapped to [0, 1)] and speed [m/s] at the
        times ``t`` (N,) [s]: the profile's (docs/phase.md), or for a fixed cycle ``t / period`` and
        the speed class's mean speed (NaN for the gaitanalysistoolkit cycle)."""
        t = np.asarray(t, dtype=np.float64)
        if self.speed_profile is not None:
            return profile_truth(self.pack(), t)
        ph = t / self.period
        v = float("nan")
        if self.dataset == "schwartz2008":
            v = fit_gait_model().speed(self.speed)
        return ph - np.floor(ph), np.full(t.shape, v)

    def mean_speed(self) -> float:
        """The profile's time-mean speed over [0, its last point] [m/s] (the speed class's for a fixed cycle)."""
        if self.speed_profile is None:
            return fit_gait_model().speed(self.speed)
        return mean_speed(self.speed_profile)

    def report(self) -> dict:
        if self.speed_profile is None:
            return super().report()
        m = fit_gait_model()
        return {"speed_profile": [[t, v] for t, v in self.speed_profile], "stride_variability": self.stride_variability,
                "seed": self.seed, "model": m.source, "mean_speed_m_s": self.mean_speed()}


@njit(cache=True, error_model="numpy")
def gait_kernel(p, t):
    """Gait's kernel: the fixed cycle's Fourier series (``p[0]``, its period, > 0) or the speed profile (``p[0] == -1``)."""
    if p[0] > 0.0:
        return fourier_kernel(p, t)
    return profile_kernel(p, t)


Gait.kernel = gait_kernel


@register("reference", "csv")
@dataclass(frozen=True, eq=False)
class CsvCycle(_CycleReference):
    """A user's gait cycle from a CSV file (columns percent, hip_deg, knee_deg), repeated every period."""

    path: str = param(REQUIRED, Text(), "CSV file of one cycle: percent (0-100), hip_deg, knee_deg (flexion positive); relative to the scenario file")
    period: float = param(1.1, Real(unit="s", low=MIN_PERIOD, high=MAX_PERIOD), "stride time")
    harmonics: int | None = param(None, Integer(low=1, high=MAX_HARMONICS, optional=True), "Fourier harmonics (default: the fewest within 0.5 deg)")

    def validate(self):
        self._fit()

    def cycle(self) -> Cycle:
        c = self.__dict__.get("_cycle")
        if c is None:
            c = read_cycle_csv(self.path)
            object.__setattr__(self, "_cycle", c)
        return c
