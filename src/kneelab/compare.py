"""``kneelab compare SUITE.toml --out DIR``: every controller on every scenario for every Monte
Carlo seed, on the batch engine, fairly (the same plants and the same sensor noise for every
controller), with a table, box plots, tracking overlays and a report.

Suite keys (a contract; ``docs/compare.md``)::

    [suite]
    name = "walking"
    scenarios = ["walk-free.toml"]   # relative to the suite file
    seeds = 100                      # Monte Carlo runs per controller and scenario
    [[controller]]                   # a scenario's [controller] keys, plus an optional label
    label = "BC"
    type = "backstepping"
    [uncertainty]                    # optional: overrides each scenario's
    distribution = "uniform"
    m2 = 0.2
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .backends import Backend, Job
from .config import load_experiment
from .experiment import refuse_wrappers
from .errors import ConfigError
from .model._kernels import PLANT_KEYS
from .controllers.phase_reference import controller_from_table
from .schema import REQUIRED, Integer, Names, Text, check_fields, keys_from_table, param, spec_fields
from .text import kind_of, printable_key
from .seeds import child_seeds
from .uncertainty import Uncertainty

SUITE_TOP = ("suite", "controller", "uncertainty")


@dataclass(frozen=True, kw_only=True)
class SuiteKeys:
    """The ``[suite]`` table of a suite file (kneelab compare, tune, benchmark), each key checked by
    its Spec (:func:`kneelab.schema.check_fields`)."""

    name: str | None = param(None, Text(optional=True), "the suite's name in the report (absent: the file's stem)")
    scenarios: tuple = param(REQUIRED, Names(item="scenario file name", example='["walk-free.toml"]', at_least=1),
                             "scenario files, relative to this file, each once")
    seeds: int = param(1, Integer(low=1, high=100_000, what="a whole number from 1 to 100000"),
                       "Monte Carlo runs per controller and scenario")
    description: str | None = param(None, Text(optional=True), "free text on what the suite shows (kneelab does not use it)")

    def __post_init__(self):
        check_fields(self, "suite")


@dataclass(frozen=True)
class SuiteController:
    """A suite's ``[[controller]]`` keys besides the controller's own (its ``type`` and fields)."""

    label: str | None = param(None, Text(optional=True), "the controller's name in the outputs (absent: its type; labels must differ)")


SUITE_KEYS = tuple(f.name for f in spec_fields(SuiteKeys))
DEG = 180.0 / math.pi
#: summary.csv's first columns (a contract: these names in this order)
SUMMARY_BASE_COLUMNS = ("controller", "scenario", "runs", "diverged", "rms_q1_deg_p50", "rms_q1_deg_p95", "rms_q2_deg_p50",
                        "rms_q2_deg_p95", "max_err_q2_deg_p95", "rms_knee_deg_p50", "rms_knee_deg_p95", "rms_torque_Nm_p50",
                        "rms_torque_rate_Nm_s_p50", "saturated_fraction_p50")
#: the percentile columns: ``<metric>_p50`` / ``<metric>_p95``
STAT_COLUMNS = tuple(c for c in SUMMARY_BASE_COLUMNS if c.endswith(("_p50", "_p95")))
#: after them, each percentile's 95 % bootstrap interval: ``<metric>_p50_lo``, ``<metric>_p50_hi``, ...
SUMMARY_CI_COLUMNS = tuple(f"{c}_{end}" for c in STAT_COLUMNS for end in ("lo", "hi"))
SUMMARY_COLUMNS = SUMMARY_BASE_COLUMNS + SUMMARY_CI_COLUMNS  #: every column of summary.csv, in order
#: pairs.csv's columns: the first nine are a contract
PAIRS_COLUMNS = ("scenario", "controller_a", "controller_b", "metric", "diff_p50", "diff_lo", "diff_hi", "p_value", "p_holm",
                 "n", "runs", "diverged_a", "diverged_b")
#: the metrics pairs.csv compares: the knee's on every scenario, the thigh's (q1) too where both joints are driven
PAIR_METRICS = ("rms_knee_deg", "rms_q1_deg")
RUN_METRICS = ("rms_q1_deg", "rms_q2_deg", "max_err_q1_deg", "max_err_q2_deg", "rms_knee_deg", "rms_torque_Nm",
               "rms_torque_rate_Nm_s", "saturated_fraction")


def load_suite(path):
    """(name, [(scenario label, Scenario)], seeds, [(label, controller)], Uncertainty | None)."""
    from .config import read_toml

    d, _shown, path = read_toml(path, "a suite", what="suite file", fix="give the path of a suite .toml file",
                                empty="give a [suite] table with its scenarios and [[controller]] tables")
    return suite_from_dict(d, path)


def scenario_labels(files: list[str]) -> list[str]:
    """A unique label per scenario file: its stem (``walk-free``), or where two files share a stem,
    as much of its path as tells them apart (``x/a``, ``y/a``), so that no two scenarios merge in
    the summary or overwrite each other's figures."""
    parts = [Path(f).with_suffix("").parts for f in files]
    labels = []
    for i, pi in enumerate(parts):
        n = 1
        while n < len(pi) and any(pj[-n:] == pi[-n:] for j, pj in enumerate(parts) if j != i):
            n += 1
        labels.append("/".join(pi[-n:]))
    if len(set(labels)) != len(labels) or len({file_label(lb) for lb in labels}) != len(labels):
        # e.g. "a.toml" and "./a.toml" resolved apart but spelled alike, or x/a.toml and x--a.toml,
        # whose figures would share a file name: numbered, so that no output overwrites another
        labels = [f"{lb}#{i}" for i, lb in enumerate(labels)]
    return labels


def file_label(label: str) -> str:
    """A scenario label as it appears in a file name (``tracking_<label>.png``, tune's
    ``best-<label>.toml``): "/" written "--". :func:`scenario_labels` keeps these unique too."""
    return label.replace("/", "--")


def suite_from_dict(d: dict, path, extra_top=()):
    """:func:`load_suite` on the parsed table ``d`` of the suite file ``path``."""
    path = Path(path)
    where = str(path)
    for k in d:
        if k not in SUITE_TOP and k not in extra_top:
            raise ConfigError(f"{where}: unknown key {printable_key(k)}; a suite has [suite], [[controller]] and [uncertainty]")
    s = d.get("suite")
    if not isinstance(s, dict):
        raise ConfigError(f"{where}: [suite] is missing or not a table; give name, scenarios and seeds")
    keys = keys_from_table(SuiteKeys, s, "suite", where)
    name = keys.name if keys.name is not None else path.stem
    files, seeds = list(keys.scenarios), keys.seeds
    scenarios, seen = [], {}
    for f in files:
        p = (path.parent / f) if not Path(f).is_absolute() else Path(f)
        if not p.is_file():
            raise ConfigError(f"{where}: suite.scenarios names {f!r}, which does not exist (looked for {str(p)!r})")
        real = p.resolve()
        if real in seen:
            raise ConfigError(f"{where}: suite.scenarios lists {f!r} twice (also as {seen[real]!r}); list each scenario once")
        seen[real] = f
        exp = load_experiment(p)
        try:
            refuse_wrappers(exp, "a suite (kneelab compare, kneelab tune)", allowed=("uncertainty",))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {f}: {exc}") from None
        scenarios.append((f, exp))
    scenarios = [(lb, exp) for lb, (_f, exp) in zip(scenario_labels([f for f, _ in scenarios]), scenarios, strict=True)]
    ctrl_t = d.get("controller")
    if isinstance(ctrl_t, dict):
        ctrl_t = [ctrl_t]
    if not isinstance(ctrl_t, list) or not ctrl_t:
        raise ConfigError(f"{where}: give at least one [[controller]] table, got {kind_of(ctrl_t)}")
    controllers, labels = [], set()
    for i, t in enumerate(ctrl_t):
        if not isinstance(t, dict):
            raise ConfigError(f"{where}: controller[{i}] must be a table, got {kind_of(t)}")
        t = dict(t)
        label = t.pop("label", t.get("type"))
        spec = spec_fields(SuiteController)[0].metadata["spec"]
        try:
            label = spec.check(label, f"controller[{i}].label")
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        if label is None:
            raise ConfigError(f"{where}: controller[{i}] needs a type (or a label and a type)")
        if label in labels:
            raise ConfigError(f"{where}: two controllers are labelled {label!r}; give each a distinct label")
        labels.add(label)
        try:
            controllers.append((label, controller_from_table(t, f"controller[{i}]")))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    unc = None
    if "uncertainty" in d:
        try:
            unc = Uncertainty.from_table(d["uncertainty"])
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return name, scenarios, seeds, controllers, unc


def plan(scenarios, seeds, controllers, unc):
    """The jobs: for each scenario the same plants and noise seeds for every controller. The plants
    are drawn from ``unc`` (else the scenario's own ``[uncertainty]``) around the scenario's
    simulated leg, its ``[plant]`` if it has one."""
    jobs, meta = [], []
    for slabel, sc in scenarios:
        u = unc if unc is not None else sc.uncertainty
        # around the scenario's simulated leg ([plant], else [model]): the controller keeps [model]
        plants = u.draw(sc.true_plant, seeds) if u is not None else {}
        noise = child_seeds(sc.seed, seeds)
        for clabel, ctrl in controllers:
            s2 = sc.replace(controller=ctrl).scenario
            jobs.append(Job(s2, plant=plants, seeds=noise))
            meta.append((clabel, slabel, s2))
    return jobs, meta


def _actuated(sc):
    return [1] if sc.model.actuated == "knee" else [0, 1]


def run_table(b, sc) -> dict:
    """Per-run metrics in the summary's units (degrees at this edge)."""
    j = _actuated(sc)
    return {
        "rms_q1_deg": b.rms_error[:, 0] * DEG, "rms_q2_deg": b.rms_error[:, 1] * DEG,
        "max_err_q1_deg": b.max_abs_error[:, 0] * DEG, "max_err_q2_deg": b.max_abs_error[:, 1] * DEG,
        "rms_knee_deg": b.rms_knee_error * DEG,
        "rms_torque_Nm": np.sqrt(np.sum(b.rms_torque[:, j] ** 2, axis=1)),
        "rms_torque_rate_Nm_s": np.sqrt(np.sum(b.rms_torque_rate[:, j] ** 2, axis=1)),
        "saturated_fraction": np.max(b.saturated_fraction[:, j], axis=1),
    }


def _pct(a, q):
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else float("nan")


def summarize(results, meta) -> list[dict]:
    """A row per controller and scenario (:data:`SUMMARY_COLUMNS`). Every percentile is over the runs
    that did not diverge (and whose metric is finite); ``diverged`` counts the others. Its 95 %
    interval is :func:`kneelab.report.stats.percentile_ci`'s over those same runs (resampled
    together for every metric), seeded by the scenario's seed, the scenario and the controller."""
    from .report.stats import generator, percentile_ci

    by_metric = {}
    for c in STAT_COLUMNS:
        by_metric.setdefault(c[:-4], []).append(c)
    rows = []
    for b, (clabel, slabel, sc) in zip(results, meta, strict=True):
        m = run_table(b, sc)
        ok = b.success
        row = {"controller": clabel, "scenario": slabel, "runs": len(b), "diverged": int(np.sum(~ok))}
        for c in STAT_COLUMNS:
            row[c] = _pct(m[c[:-4]][ok], int(c[-2:]))
        # the metrics with the same finite runs are resampled together (usually all of them)
        groups = {}
        for metric in by_metric:
            keep = ok & np.isfinite(m[metric])
            groups.setdefault(keep.tobytes(), (keep, []))[1].append(metric)
        for keep, metrics in groups.values():
            x = np.stack([m[k][keep] for k in metrics])
            lo, hi = percentile_ci(x, (50, 95), generator(sc.seed, "summary", slabel, clabel, *metrics))
            for j, metric in enumerate(metrics):
                for c in by_metric[metric]:
                    qi = 0 if c.endswith("_p50") else 1
                    row[f"{c}_lo"], row[f"{c}_hi"] = float(lo[qi, j]), float(hi[qi, j])
        rows.append(row)
    return rows


def _knee_only(sc) -> bool:
    return sc.model.actuated == "knee"


def pairs_rows(results, meta, rows) -> list[dict]:
    """pairs.csv (:data:`PAIRS_COLUMNS`): for every scenario and every pair of controllers (a
    before b in the suite), the paired differences a - b of a metric over the plants where neither
    run diverged (``n`` of ``runs``; a negative difference: a's error is smaller), their median, the
    median's 95 % percentile-bootstrap interval, the Wilcoxon signed-rank p-value, and Holm's
    adjustment over the scenario's rows (one family per scenario: every pair and metric that its
    verdict in report.md rests on). The knee's RMS everywhere; the thigh's (``rms_q1_deg``) too
    where both joints are driven."""
    from .report.stats import generator, holm, percentile_ci, wilcoxon_p

    div = {(r["scenario"], r["controller"]): r["diverged"] for r in rows}
    by_sc = {}
    for b, (clabel, slabel, sc) in zip(results, meta, strict=True):
        by_sc.setdefault(slabel, []).append((clabel, b, sc, run_table(b, sc)))
    out = []
    for slabel, items in by_sc.items():
        metrics = PAIR_METRICS[:1] if _knee_only(items[0][2]) else PAIR_METRICS
        for i, (ca, ba, sc, ma) in enumerate(items):
            for cb, bb, _sc, mb in items[i + 1:]:
                for metric in metrics:
                    keep = ba.success & bb.success & np.isfinite(ma[metric]) & np.isfinite(mb[metric])
                    d = ma[metric][keep] - mb[metric][keep]
                    lo, hi = percentile_ci(d, (50,), generator(sc.seed, "pairs", slabel, ca, cb, metric))
                    out.append({"scenario": slabel, "controller_a": ca, "controller_b": cb, "metric": metric,
                                "diff_p50": float(np.median(d)) if d.size else float("nan"),
                                "diff_lo": float(lo[0]), "diff_hi": float(hi[0]), "p_value": wilcoxon_p(d),
                                "n": int(d.size), "runs": len(ba), "diverged_a": div[(slabel, ca)], "diverged_b": div[(slabel, cb)]})
    for slabel in by_sc:
        family = [r for r in out if r["scenario"] == slabel]
        for r, ph in zip(family, holm([r["p_value"] for r in family]), strict=True):
            r["p_holm"] = float(ph)
    return out


def _fmt(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _csv(rows, columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in columns])
    return buf.getvalue()


def runs_rows(results, meta) -> tuple[list[dict], list[str]]:
    rows = []
    for b, (clabel, slabel, sc) in zip(results, meta):
        m = run_table(b, sc)
        for i in range(len(b)):
            r = {"controller": clabel, "scenario": slabel, "run": i, "seed": int(b.seeds[i]),
                 "status": "ok" if b.success[i] else "diverged", "failure_time_s": float(b.failure_time[i])}
            r.update({k: float(m[k][i]) for k in RUN_METRICS})
            for k in PLANT_KEYS:
                r[f"plant_{k}"] = float(b.plant[k][i]) if k in b.plant else float(getattr(sc.true_plant.params, k))
            rows.append(r)
    cols = ["controller", "scenario", "run", "seed", "status", "failure_time_s", *RUN_METRICS, *[f"plant_{k}" for k in PLANT_KEYS]]
    return rows, cols


def least_holm_p(n: int, m: int) -> float:
    """The least Holm-adjusted p-value of a family of ``m`` exact two-sided Wilcoxon tests on ``n``
    paired plants: ``m * 2 / 2^n`` (every difference of one sign), capped at 1."""
    return min(1.0, m * 2.0 / 2.0 ** n)


def plants_needed(m: int) -> int:
    """The fewest paired plants with which a family of ``m`` Wilcoxon tests can show a difference."""
    from .report.stats import ALPHA

    n = 1
    while least_holm_p(n, m) >= ALPHA:
        n += 1
    return n


METRIC_NAMES = {"rms_knee_deg": "knee RMS", "rms_q1_deg": "thigh (q1) RMS"}


def _ci(r, c) -> str:
    lo, hi = r[f"{c}_lo"], r[f"{c}_hi"]
    v = _fmt(r[c])
    if not v or math.isnan(lo):
        return v
    return f"{v} ({lo:.3g}-{hi:.3g})"


def _detectable(p) -> int:
    """-1 if controller_a's error is detectably smaller, +1 if controller_b's, 0 if neither: the
    median difference's interval excludes 0 and the Holm-adjusted p-value is below 0.05."""
    from .report.stats import ALPHA

    lo, hi, ph = p["diff_lo"], p["diff_hi"], p["p_holm"]
    if math.isnan(lo) or math.isnan(ph) or not ph < ALPHA:
        return 0
    return -1 if hi < 0 else (1 if lo > 0 else 0)


def _effect(p, flip=False) -> str:
    """``knee RMS A - B -1.2 deg (95 % CI -1.5 to -0.9, Holm p = 0.004, 8 plants)``; ``flip`` reads it as B - A."""
    a, b = p["controller_a"], p["controller_b"]
    d, lo, hi = p["diff_p50"], p["diff_lo"], p["diff_hi"]
    if flip:
        a, b, d, lo, hi = b, a, -d, -hi, -lo
    name = METRIC_NAMES.get(p["metric"], p["metric"])
    if p["n"] == 0:
        return f"{name}: no plant on which both completed"
    if math.isnan(lo):
        return f"{name} {a} - {b} {d:+.3g} deg on the only plant both completed (too few for an interval or a test)"
    return (f"{name} {a} - {b} {d:+.3g} deg (paired median; 95 % CI {lo:+.3g} to {hi:+.3g}, Holm p = {p['p_holm']:.2g}, "
            f"{p['n']} plants)")


def _testable(ps) -> bool:
    """Whether a pair's rows ``ps`` have an interval (2 or more plants on which both completed)."""
    return any(p["n"] >= 2 for p in ps)


def verdict(ps) -> tuple[str | None, str]:
    """Who is better in one pair of controllers on one scenario, from its pairs.csv rows ``ps`` (one
    per judged metric): ``(winner or None, sentence)``. The rules (docs/compare.md):

    * a controller that diverged in more runs than the other is never declared better than it;
    * a difference counts when the paired median's 95 % interval excludes 0 and Holm's p < 0.05;
    * a controller is better when it is detectably better on at least one judged metric (the knee;
      and the thigh where both joints are driven) and detectably worse on none, or when it diverged
      in fewer runs and is detectably worse on none;
    * otherwise "no detectable difference", or a trade-off (better on one joint and worse on the
      other, or closer tracking bought with more divergence), which names no winner.
    """
    p0 = ps[0]
    a, b, da, db, runs = p0["controller_a"], p0["controller_b"], p0["diverged_a"], p0["diverged_b"], p0["runs"]
    signs = {p["metric"]: _detectable(p) for p in ps}
    tracking = set(signs.values()) - {0}
    t = None if not tracking else (a if tracking == {-1} else b if tracking == {1} else "split")
    div = "" if da == db else f" {a} diverged in {da} of {runs} runs, {b} in {db}."
    robust = None if da == db else (a if da < db else b)
    if robust is not None and t in (None, robust):
        w = robust
    elif robust is None and t in (a, b):
        w = t
    else:
        w = None
    effects = "; ".join(_effect(p, flip=(w == b)) for p in ps)
    if w is not None:
        why = "" if t == w else " (fewer divergences; tracking on the common plants: no detectable difference)"
        loser = b if w == a else a
        return w, f"**{w}** is better than {loser}{why}: {effects}.{div}"
    if t == "split":
        good = [METRIC_NAMES.get(m, m) for m, sg in signs.items() if sg == -1]
        bad = [METRIC_NAMES.get(m, m) for m, sg in signs.items() if sg == 1]
        return None, (f"{a} and {b} trade off: {a} is better on {', '.join(good)}, {b} on {', '.join(bad)} ({effects}); "
                      f"neither is declared better.{div}")
    if robust is not None:  # t is the controller that diverged more
        return None, (f"{t} tracks closer than {robust} where both completed ({effects}), but diverged in more runs:"
                      f"{div} Neither is declared better.")
    return None, f"{a} and {b}: no detectable difference ({effects})."


#: the effort metrics a tracking verdict is weighed against: (summary column, name, unit)
EFFORT = (("rms_torque_rate_Nm_s_p50", "torque rate", "N m/s"), ("rms_torque_Nm_p50", "RMS torque", "N m"),
          ("saturated_fraction_p50", "saturated fraction", ""))
WORSE = 1.05  #: a median this many times the other's (or more) is "higher" in a trade-off sentence


def _num(v) -> str:
    return f"{v:.3g}"


def tradeoff(w: dict, others: list[dict]) -> str:
    """What the winner ``w`` (a summary row) pays against each of ``others`` (their rows) on the
    metrics the summary has besides tracking (:data:`EFFORT`) and on divergence, from the
    medians: ``"It pays for it with a median torque rate 3.3x BC's (1.23e+03 against 374 N m/s)."``,
    or that it is higher on none of them. One sentence."""
    parts, names = [], [r["controller"] for r in others]
    for col, what, unit in EFFORT:
        for o in others:
            a, b = float(w[col]), float(o[col])
            if not (math.isfinite(a) and math.isfinite(b)) or a <= 0:
                continue
            u = f" {unit}" if unit else ""
            if b > 0 and a >= WORSE * b:
                parts.append(f"a median {what} {a / b:.2g}x {o['controller']}'s ({_num(a)} against {_num(b)}{u})")
            elif b == 0:
                parts.append(f"a median {what} of {_num(a)}{u} where {o['controller']}'s is 0")
    for o in others:
        if w["diverged"] > o["diverged"]:
            parts.append(f"{w['diverged']} diverged runs of {w['runs']} against {o['controller']}'s {o['diverged']}")
    if not parts:
        return (f"It is not higher than {', '.join(names)} on torque rate, RMS torque or saturation either "
                f"(medians within {100 * (WORSE - 1):.0f} % or lower).")
    return f"It pays for it with {'; '.join(parts)}."


def report_md(name, rows, seeds, unc_desc, pairs=(), fmt="png") -> str:
    from .report.stats import ALPHA, RESAMPLES

    lines = [f"# kneelab compare: {name}", "", f"{seeds} Monte Carlo run(s) per controller and scenario; {unc_desc}.",
             "Every controller saw the same plants and the same sensor noise. Percentiles are over the runs that",
             "did not diverge; diverged runs are counted, never dropped silently.",
             f"Intervals are 95 % percentile-bootstrap intervals ({RESAMPLES} resamples, seeded by the scenario's seed)",
             "over the same completed runs. Who is better is judged on the same plants, paired: the median of the",
             "per-plant differences of the RMS error, its 95 % interval, and the Wilcoxon signed-rank test with Holm's",
             "correction over each scenario's comparisons (its rows of `pairs.csv`); a plant on which either controller diverged",
             "is left out of that pair, and a controller that diverged in more runs is never declared better.", ""]
    if seeds == 1:
        lines += ["With 1 run, p50 and p95 are that run's values; there is no interval and no test.", ""]
    elif seeds < 20:
        lines += [f"With {seeds} runs (fewer than 20) p95 is no tail estimate: it lies between the two largest runs",
                  "(numpy's linear interpolation), so read it as the maximum; its interval's upper end is the maximum itself.", ""]
    by_sc, pairs_by = {}, {}
    for r in rows:
        by_sc.setdefault(r["scenario"], []).append(r)
    for p in pairs:
        pairs_by.setdefault(p["scenario"], {}).setdefault((p["controller_a"], p["controller_b"]), []).append(p)
    for sname, rs in by_sc.items():
        sp = pairs_by.get(sname, {})
        both = any(p["metric"] == "rms_q1_deg" for ps in sp.values() for p in ps)
        q1h, q1s = (" q1 RMS p50 (95 % CI) |", "---|") if both else ("", "")
        lines += [f"## {sname}", "", f"| controller | runs | diverged | knee RMS p50 [deg] (95 % CI) | knee RMS p95 (95 % CI) |{q1h} "
                  "q2 RMS p50 | RMS torque p50 [N m] | torque rate p50 [N m/s] | saturated p50 |",
                  f"|---|---|---|---|---|{q1s}---|---|---|---|"]
        for r in rs:
            q1 = f" {_ci(r, 'rms_q1_deg_p50')} |" if both else ""
            lines.append(f"| {r['controller']} | {r['runs']} | {r['diverged']} | {_ci(r, 'rms_knee_deg_p50')} | {_ci(r, 'rms_knee_deg_p95')} |"
                         f"{q1} {_fmt(r['rms_q2_deg_p50'])} | {_fmt(r['rms_torque_Nm_p50'])} | {_fmt(r['rms_torque_rate_Nm_s_p50'])} | "
                         f"{_fmt(r['saturated_fraction_p50'])} |")
        lines.append("")
        few = [r["controller"] for r in rs if seeds >= 20 and 0 < r["runs"] - r["diverged"] < 20]
        if few:
            lines += [f"{', '.join(few)} completed fewer than 20 runs here: their p95 is about the maximum.", ""]
        judged = "both joints (the knee's and the thigh's RMS)" if both else "the knee's RMS"
        verdicts = {k: verdict(ps) for k, ps in sp.items()}
        labels = [r["controller"] for r in rs]
        wins = {c: sum(1 for w, _ in verdicts.values() if w == c) for c in labels}
        best = [c for c in labels if len(labels) > 1 and wins[c] == len(labels) - 1]
        if len(labels) < 2:
            lines.append("One controller: nothing to compare.")
        elif best:
            row = {r["controller"]: r for r in rs}
            lines.append(f"**{best[0]}** is the best here, judged on {judged}: it tracks better than every other controller. "
                         + tradeoff(row[best[0]], [r for r in rs if r["controller"] != best[0]]))
        elif not any(w for w, _ in verdicts.values()) and not any(_testable(ps) for ps in sp.values()):
            lines.append("No two controllers both completed 2 or more of the same plants here: no interval, no test, "
                         "and no controller is declared better (the table gives the runs).")
        elif not any(w for w, _ in verdicts.values()):
            lines.append(f"No detectable difference between any two controllers here, judged on {judged}.")
        else:
            lines.append(f"No controller is better than every other here, judged on {judged}.")
        lines.append("")
        order = sorted(verdicts, key=lambda k: (best[0] not in k) if best else False)
        # a pair without a winner and without 2 common plants says nothing: named once, not one bullet each
        row = {r["controller"]: r for r in rs}
        # a winner's trade-off, said once: in the line above for the best, in its pair's bullet for any other winner
        bullets = [f"- {verdicts[k][1]}" + ("" if verdicts[k][0] in (None, *best[:1]) else " " + tradeoff(
            row[verdicts[k][0]], [row[c] for c in k if c != verdicts[k][0]]))
                   for k in order if verdicts[k][0] is not None or _testable(sp[k])]
        mute = [f"{a} and {b}" for a, b in order if verdicts[(a, b)][0] is None and not _testable(sp[(a, b)])]
        if mute and len(mute) < len(order):
            bullets.append(f"- Fewer than 2 plants on which both completed, so no interval and no test: {'; '.join(mute)}.")
        tested = [p for ps in sp.values() for p in ps if not math.isnan(p["p_value"])]
        n_most = max((p["n"] for p in tested), default=0)
        if n_most >= 2 and least_holm_p(n_most, len(tested)) >= ALPHA:
            bullets.append(f"- With {n_most} paired plants and {len(tested)} comparisons, the least Holm-adjusted p-value the "
                           f"Wilcoxon test can give is {least_holm_p(n_most, len(tested)):.2g}, not below 0.05: no difference "
                           f"can be detected here; it takes at least {plants_needed(len(tested))} seeds.")
        for r in rs:
            if r["diverged"]:
                every = " (every run: no metric to report)" if r["diverged"] == r["runs"] else ""
                bullets.append(f"- {r['controller']}: {r['diverged']} of {r['runs']} runs diverged{every}.")
        lines += (bullets + [""]) if bullets else []
    lines += ["## Files", "", "`summary.csv` (with the intervals), `pairs.csv` (every pair of controllers per scenario), "
              f"`runs.csv` (every run with its seed and drawn plant), `box_*.{fmt}`, `tracking_*.{fmt}` (each scenario's own "
              "plant, no Monte Carlo draw)."]
    return "\n".join(lines) + "\n"


FIGURE_ROWS = 5000  #: the most rows a tracking figure's run logs (its memory is then a few MB)


def figure_scenario(sc):
    """``sc`` logging at most :data:`FIGURE_ROWS` rows (a larger ``log_every``; the same run, the
    same metrics, since those are over every sample): what a tracking figure draws, in bounded
    memory however long the run, where ``sc``'s own logs might not fit (a run ``kneelab simulate``
    refuses under its ``--max-memory``)."""
    every = max(sc.log_every, -(-sc.n_steps // (FIGURE_ROWS - 1)))
    return sc if every == sc.log_every else sc.replace(log_every=every)


def plant_note(sc) -> str:
    """Which leg a tracking figure shows: the scenario's own simulated leg, not a Monte Carlo draw."""
    which = "[plant]" if sc.plant is not None else "[model] (no [plant]: the nominal leg)"
    return f"the scenario's own plant, {which}, no Monte Carlo draw"


def _figures(results, meta, rows, fmt="png", tracked=None) -> dict:
    from .report import figures

    files = {}
    by_sc = {}
    for b, (clabel, slabel, sc) in zip(results, meta):
        by_sc.setdefault(slabel, []).append((clabel, b, sc))
    for metric, label in (("rms_knee_deg", "knee RMS error [deg]"), ("rms_torque_Nm", "RMS torque [N m]"),
                          ("rms_torque_rate_Nm_s", "RMS torque rate [N m/s]")):
        data = {s: [(c, run_table(b, sc)[metric][b.success]) for c, b, sc in v] for s, v in by_sc.items()}
        div = {s: {c: (int(np.sum(~b.success)), len(b)) for c, b, _sc in v} for s, v in by_sc.items()}
        files[f"box_{metric}.{fmt}"] = figures.save(figures.boxes(data, label, div), fmt)
    for slabel, v in by_sc.items():
        runs = {}
        for clabel, _b, sc in v:
            from .engine import simulate

            runs[clabel] = simulate(figure_scenario(sc), throw=False)
        if tracked is not None:  # report.html draws the same runs
            tracked[slabel] = runs
        title = f"{slabel}: knee tracking on {plant_note(v[0][2])}"
        files[f"tracking_{file_label(slabel)}.{fmt}"] = figures.save(figures.cycle_overlay(runs, title), fmt)
    return files


def compare(suite_path, out_dir, backend="local", scheduler=None, progress=False, fmt="png") -> dict:
    """Run a suite and write its files into ``out_dir`` (all or nothing; the figures in format
    ``fmt``: png, pdf or svg); returns the summary rows."""
    from ._io import check_out_dir
    from .cliutil import figure_format_error

    if figure_format_error(fmt):
        raise ConfigError(figure_format_error(fmt))
    check_out_dir(out_dir)
    name, scenarios, seeds, controllers, unc = load_suite(suite_path)
    return run_suite(out_dir, name, scenarios, seeds, controllers, unc, backend, scheduler, progress, fmt=fmt)


def run_suite(out_dir, name, scenarios, seeds, controllers, unc, backend="local", scheduler=None, progress=False,
              extra_files=None, appendix="", fmt="png", html_parts=()) -> dict:
    """:func:`compare` on a suite already read (``kneelab benchmark`` runs its tuned and given
    controllers through it): ``extra_files`` ({name: data}) are written with compare's, and
    ``appendix`` (Markdown) ends report.md."""
    from . import provenance
    from ._io import Staged

    jobs, meta = plan(scenarios, seeds, controllers, unc)
    total = sum(j.n for j in jobs)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=total, unit="run", desc="compare", leave=False, disable=not sys.stderr.isatty())
    try:
        with Backend(backend, scheduler) as be:
            results = be.run(jobs, progress=(bar.update if bar is not None else None))
    finally:
        if bar is not None:
            bar.close()
    rows = summarize(results, meta)
    add_intent_metrics(rows, results, meta)
    runs, run_cols = runs_rows(results, meta)
    if unc is not None:
        unc_desc = f"plants drawn {unc.distribution}ly with spreads {unc.spreads} (seed {unc.seed})"
    else:
        unc_desc = "the plants of each scenario (its [uncertainty] if any)"
    pairs = pairs_rows(results, meta, rows)
    files = {"summary.csv": _csv(rows, SUMMARY_COLUMNS), "runs.csv": _csv(runs, run_cols), "pairs.csv": _csv(pairs, PAIRS_COLUMNS)}
    report = report_md(name, rows, seeds, unc_desc, pairs, fmt)
    files["summary.md"] = report.split("## Files")[0]
    block = provenance.provenance()
    files["report.md"] = provenance.with_line(report + appendix, block)
    tracked = {}
    files.update(_figures(results, meta, rows, fmt, tracked))
    from .report.html import compare_page

    files["report.html"] = compare_page(name, files["report.md"], runs, tracked, html_parts, provenance=block).write
    files.update(extra_files or {})
    with Staged(out_dir) as st:
        for k, v in files.items():
            st.write(k, v)
        st.commit()
    return {"rows": rows, "runs": runs, "pairs": pairs}


#: compare's summary columns scored against the wearer's intent (docs/phase.md), after SUMMARY_COLUMNS
INTENT_COLUMNS = ("rms_intent_knee_deg_p50", "rms_intent_knee_deg_p95", "phase_error_pct_p50", "phase_error_pct_p95")


def run_scenario(sc, b, i: int):
    """Run ``i`` of the batch ``b`` of ``sc`` as one scenario: its drawn plant and its seed."""
    sc2 = sc.replace(seed=int(b.seeds[i]))
    if b.plant:
        sc2 = sc2.replace(plant=sc.true_plant.replace(**{k: float(v[i]) for k, v in b.plant.items()}))
    return sc2


def add_intent_metrics(rows, results, meta) -> None:
    """Fill :data:`INTENT_COLUMNS` of the summary rows (NaN where they do not apply): for a
    ``speed_profile`` walk, the percentiles of the knee's RMS deviation from the intent (the batch's
    knee RMS, over every sample), and for a ``reference = "phase"`` controller those of the phase
    error (each run that did not diverge simulated again with its plant and seed, logging every
    control sample: :func:`kneelab.metrics.phase_error_pct`)."""
    from .engine import simulate
    from .metrics import is_intent_run, phase_error_pct

    for row, b, (_clabel, _slabel, sc) in zip(rows, results, meta):
        row.update({k: float("nan") for k in INTENT_COLUMNS})
        if not is_intent_run(sc):
            continue
        ok = b.success
        knee = b.rms_knee_error[ok] * DEG
        row["rms_intent_knee_deg_p50"], row["rms_intent_knee_deg_p95"] = _pct(knee, 50), _pct(knee, 95)
        if getattr(sc.controller, "reference", None) != "phase":
            continue
        every = sc.steps_per_control
        pe = [phase_error_pct(simulate(run_scenario(sc, b, i).replace(log_every=every), throw=False)) for i in np.nonzero(ok)[0]]
        pe = np.array([np.nan if x is None else x for x in pe], dtype=float)
        row["phase_error_pct_p50"], row["phase_error_pct_p95"] = _pct(pe, 50), _pct(pe, 95)


SUMMARY_COLUMNS = SUMMARY_COLUMNS + INTENT_COLUMNS


def keys_tables() -> str:
    """The keys of a suite's ``[suite]`` and its ``[[controller]]``'s own as Markdown (``docs/compare.md``'s ``<!-- suite-keys -->``)."""
    from .schema import keys_markdown

    return (f"### `[suite]`\n\n{keys_markdown(SuiteKeys)}\n\n"
            f"### `[[controller]]` (besides the controller's `type` and keys)\n\n{keys_markdown(SuiteController)}\n")
