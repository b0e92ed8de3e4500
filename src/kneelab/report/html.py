"""``report.html``: one self-contained, interactive page per output folder (compute first, render here).

Every command that writes a ``report.md`` (or a table and a figure) also writes ``report.html`` from
the data it has already computed: plotly figures with plotly.js inlined once (nothing is fetched
when the page is viewed), selectors that choose the plant, run, controller or joint a figure shows,
a click on an evaluation or a run that shows its details, and the tables of ``report.md``.

The page checks its own figures when it opens: a trace without a finite point is a ``console.error``
(``kneelab: empty trace ...``), so that a browser test that fails on console errors also fails on a
plot whose data went missing. Angles are shown in degrees (converted here, as in
:mod:`kneelab.report.figures`).
"""

from __future__ import annotations

import html as _html
import json
import math
import re
import shutil
import warnings

import numpy as np

from ..errors import ConfigError

DEG = 180.0 / math.pi
#: the most points one trace keeps (a longer one is thinned evenly, its first and last samples kept)
MAX_POINTS = 2500
#: the most supervisor events drawn and listed (a run that raises one per tick would otherwise fill the page)
MAX_EVENTS = 500
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")


# ----------------------------------------------------------------------------------------------- values
def _num(v):
    """A JSON number, rounded to 7 significant digits (what a plot can show); None for NaN/inf."""
    v = float(v)
    if not math.isfinite(v):
        return None
    return float(f"{v:.7g}")


def _clean(v):
    """JSON-safe: numpy arrays and scalars to lists and floats, non-finite floats to None."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return [_clean(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _num(v)
    return v


def thin(*arrays, n: int = MAX_POINTS):
    """The same evenly spaced rows of each array (at most ``n``, the first and last kept)."""
    m = len(arrays[0])
    if m <= n:
        return arrays if len(arrays) > 1 else arrays[0]
    idx = np.unique(np.linspace(0, m - 1, n).round().astype(int))
    out = tuple(np.asarray(a)[idx] for a in arrays)
    return out if len(out) > 1 else out[0]


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not math.isfinite(float(v)) else f"{float(v):.6g}"
    if v is None:
        return ""
    return str(v)


# ----------------------------------------------------------------------------------------------- markdown
_INLINE = [
    (re.compile(r"`([^`]+)`"), r"<code>\1</code>"),
    (re.compile(r"\*\*([^*]+)\*\*"), r"<strong>\1</strong>"),
    (re.compile(r"(?<![*\w])\*([^*\s][^*]*)\*(?![*\w])"), r"<em>\1</em>"),
]


def _inline(text: str) -> str:
    s = _html.escape(text, quote=False)
    for pat, rep in _INLINE:
        s = pat.sub(rep, s)
    return s


def _cells(line: str) -> list[str]:
    s = line.strip()
    if s.startswith("|"):
        s = s[1:]
    if s.endswith("|"):
        s = s[:-1]
    return [c.strip() for c in s.split("|")]


def markdown_html(md: str, shift: int = 0) -> str:
    """The Markdown that kneelab's reports use, as HTML: headings, paragraphs, ``-`` lists, pipe
    tables (their first row the header), ``**bold**``, ``*em*`` and ``code``. Images (``![..](..)``)
    are left out: the page's interactive figures stand for them. ``shift``: levels added to every
    heading (``# x`` with ``shift=1`` is an ``<h2>``)."""
    out, para, items = [], [], []
    lines = md.splitlines()

    def flush():
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()
        if items:
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
            items.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        s = line.strip()
        if not s or s.startswith("!["):
            flush()
        elif s.startswith("#"):
            flush()
            hashes = len(s) - len(s.lstrip("#"))
            level = min(hashes + shift, 6)
            out.append(f"<h{level}>{_inline(s[hashes:].strip())}</h{level}>")
        elif s.startswith("|") and i + 1 < len(lines) and re.fullmatch(r"\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?", lines[i + 1].strip()):
            flush()
            head = _cells(s)
            rows = []
            i += 2
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            out.append(table_html(head, rows, inline=True))
            continue
        elif s.startswith("- "):
            if para:
                out.append(f"<p>{_inline(' '.join(para))}</p>")
                para.clear()
            items.append(s[2:])
        elif items and line.startswith("  "):  # a list item's continuation line
            items[-1] += " " + s
        else:
            if items:
                flush()
            para.append(s)
        i += 1
    flush()
    return "\n".join(out)


def table_html(head, rows, inline: bool = False) -> str:
    """An HTML table: ``head`` the column names, ``rows`` lists of cells (``inline``: Markdown cells)."""
    cell = _inline if inline else (lambda v: _html.escape(_fmt(v)))
    h = "".join(f"<th>{cell(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{cell(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="kl-table"><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>'


# ----------------------------------------------------------------------------------------------- the page
class Page:
    """An HTML report being assembled: Markdown, tables, figures, selectors and click-details, then
    :meth:`render` (one string, plotly.js inlined once)."""

    def __init__(self, title: str, kind: str, provenance: dict | None = None):
        if provenance is not None and not isinstance(provenance, dict):
            raise ConfigError(f"provenance = {provenance!r} must be a dict (name: value) or None")
        self.title, self.kind, self.provenance = title, kind, provenance
        self.blocks: list[str] = []
        self.figures: list[str] = []

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(f"<h{level}>{_html.escape(text)}</h{level}>")

    def markdown(self, md: str) -> None:
        self.blocks.append(f'<div class="kl-md">{markdown_html(md, shift=1)}</div>')

    def note(self, text: str) -> None:
        self.blocks.append(f'<p class="kl-note">{_html.escape(text)}</p>')

    def table(self, head, rows, caption: str | None = None) -> None:
        cap = f"<h4>{_html.escape(caption)}</h4>" if caption else ""
        self.blocks.append(cap + table_html(head, rows))

    def figure(self, fid: str, data: list[dict], layout: dict, details: str | None = None, height: int = 420) -> None:
        """A plotly figure ``fid`` (its traces as plotly dicts). A trace's ``meta.group`` ties it to the
        page's selectors (a trace without one is always shown); ``details``: the id of a
        :meth:`details` block that a click on a point with ``customdata`` (an index) fills."""
        if not re.fullmatch(r"[A-Za-z][\w-]*", fid) or fid in self.figures:
            raise ConfigError(f"figure id {fid!r} must be a new name of letters, digits, '-' and '_'")
        import plotly.graph_objects as go

        lay = {"height": height, "margin": {"l": 60, "r": 20, "t": 50, "b": 50}, "hovermode": "closest", **layout}
        # plotly checks every property name (the arrays left out: checking them is slow), and
        # expands the template; the arrays are written here, 7 significant digits each
        go.Figure(data=[_skeleton(t) for t in data])
        spec_layout = {**go.Layout(lay).to_plotly_json(), "template": _template()}
        self.figures.append(fid)
        attr = f' data-details="{details}"' if details else ""
        text = '{"data":' + _dumps(list(data)) + ',"layout":' + _dumps(spec_layout) + "}"
        self.blocks.append(f'<div class="kl-fig" id="{fid}"{attr}></div>'
                           f'<script type="application/json" id="{fid}-spec">{_safe(text)}</script>')

    def selector(self, label: str, figures: list[str], options: list[str], value: str | None = None, all_option: bool = True) -> None:
        """A drop-down that shows, in ``figures``, the traces whose ``meta.group`` is the chosen option
        (and those without a group); ``all_option`` adds "all", which shows every trace."""
        opts = (["*"] if all_option else []) + list(options)
        value = value if value is not None else opts[0]
        sid = f"sel-{len(self.blocks)}"
        o = "".join(f'<option value="{_html.escape(v)}"{" selected" if v == value else ""}>{_html.escape("all" if v == "*" else v)}</option>'
                    for v in opts)
        self.blocks.append(f'<p class="kl-control"><label for="{sid}">{_html.escape(label)}</label> '
                           f'<select class="kl-select" id="{sid}" data-figs="{",".join(figures)}">{o}</select></p>')

    def details(self, did: str, columns: list[str], rows: list[list], bars: dict | None = None, start: int | None = 0,
                prompt: str = "Click a point to show its details here.", titles: list[str] | None = None) -> None:
        """The block a click fills: row ``customdata`` of ``rows`` as a table (``columns`` its names)
        and, with ``bars = {"column": k, "names": [...], "low": [...], "high": [...], "log": [...],
        "title": ...}``, row[k] (a vector) drawn as bars, each at its place between its bounds."""
        if titles is not None and len(titles) != len(rows):
            raise ConfigError(f"details {did!r}: {len(titles)} titles for {len(rows)} rows; give one title per row")
        payload = {"columns": columns, "rows": _clean(rows), "bars": _clean(bars), "start": start, "prompt": prompt, "titles": titles}
        self.blocks.append(f'<div class="kl-details" id="{did}"><p class="kl-detail-title">{_html.escape(prompt)}</p>'
                           f'<div class="kl-detail-fig" id="{did}-fig"></div><div class="kl-detail-table"></div></div>'
                           f'<script type="application/json" id="{did}-data">{_script_json(payload)}</script>')

    def _parts(self):
        """The page's text, piece by piece (plotly.js: None, written from its file)."""
        foot = ""
        if self.provenance:
            foot = ('<footer class="kl-provenance">' + "; ".join(f"{_html.escape(str(k))}: {_html.escape(_fmt(v))}"
                                                                 for k, v in self.provenance.items()) + "</footer>")
        yield (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{_html.escape(self.title)}</title>'
               f'<meta name="generator" content="kneelab report/{self.kind}"><style>{_CSS}</style><script>')
        yield None
        yield f'</script></head>\n<body data-kind="{self.kind}"><main><h1>{_html.escape(self.title)}</h1>\n'
        for b in self.blocks:
            yield b + "\n"
        yield f"</main>{foot}<script>{_JS}</script></body></html>\n"

    def render(self) -> str:
        """The page as one string."""
        from plotly.offline import get_plotlyjs

        return "".join(get_plotlyjs() if p is None else p for p in self._parts())

    def write(self, fh) -> None:
        """Write the page (UTF-8) into the binary file ``fh``, plotly.js copied from its file in
        pieces: what a command with a memory budget (``kneelab simulate``, ``kneelab run``) gives
        to its output folder's writer, so that the page never sits whole in memory."""
        for p in self._parts():
            if p is not None:
                fh.write(p.encode("utf-8"))
                continue
            with _plotly_js() as src:
                shutil.copyfileobj(src, fh, 1 << 20)


def _plotly_js():
    """plotly.js as plotly ships it (the file plotly.offline.get_plotlyjs reads), opened binary."""
    from importlib.resources import files

    return (files("plotly") / "package_data" / "plotly.min.js").open("rb")


_TEMPLATE = []


def _template() -> dict:
    """plotly's "plotly_white" template as plotly.js reads it (expanded once per process)."""
    if not _TEMPLATE:
        import plotly.io as pio

        _TEMPLATE.append(pio.templates["plotly_white"].to_plotly_json())
    return _TEMPLATE[0]


def _safe(text: str) -> str:
    """JSON text that is safe inside a <script> element."""
    return text.replace("</", "<\\/")


def _script_json(v) -> str:
    return _safe(json.dumps(_clean(v), allow_nan=False, separators=(",", ":")))


def _skeleton(v):
    """``v`` with its arrays emptied (what plotly's property check needs)."""
    if isinstance(v, dict):
        return {k: _skeleton(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return []
    if isinstance(v, (list, tuple)) and len(v) > 8 and all(isinstance(x, (int, float, np.number)) for x in v[:8]):
        return []
    return v


def _dumps(v) -> str:
    """Compact JSON of plotly dicts and lists, numpy arrays included (7 significant digits; NaN and
    infinities as null)."""
    if isinstance(v, dict):
        return "{" + ",".join(json.dumps(str(k)) + ":" + _dumps(x) for k, x in v.items()) + "}"
    if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.ndim == 1:
        if not v.size:
            return "[]"
        txt = np.char.mod("%.7g", v)
        txt[~np.isfinite(v)] = "null"
        return "[" + ",".join(txt.tolist()) + "]"
    if isinstance(v, np.ndarray):
        return _dumps(v.tolist())
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_dumps(x) for x in v) + "]"
    return json.dumps(_clean(v), allow_nan=False)


_CSS = """body{font-family:system-ui,sans-serif;margin:0;color:#222;background:#fff}main{max-width:1150px;margin:auto;padding:1em 2em}
h1{font-size:1.5em}h2{margin-top:1.6em;border-bottom:1px solid #ddd}.kl-table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
.kl-table td,.kl-table th{border:1px solid #ccc;padding:.25em .55em;text-align:left}.kl-table th{background:#f3f3f3}
.kl-fig{width:100%;min-height:300px}.kl-details{border:1px solid #ddd;padding:.5em;margin:.5em 0}.kl-detail-title{font-weight:bold}
.kl-note{color:#555;font-size:.9em}.kl-control{margin:.3em 0}footer{color:#666;font-size:.8em;padding:1em 2em;border-top:1px solid #ddd}
code{background:#f5f5f5;padding:0 .2em}"""

# The page's script: draw every figure, check that none has an empty trace, wire the selectors and
# the click-details. Errors go to the console, where the browser tests look.
_JS = r"""
(function () {
function finite(a) {
  if (a == null) return false;
  if (!Array.isArray(a)) return typeof a === 'number' && isFinite(a);
  for (var i = 0; i < a.length; i++) {
    var v = a[i];
    if (Array.isArray(v)) { if (finite(v)) return true; }
    else if (typeof v === 'number' && isFinite(v)) return true;
  }
  return false;
}
function hasPoints(t) {
  var keys = ['y', 'x', 'z', 'values'];
  for (var k = 0; k < keys.length; k++) { if (t[keys[k]] !== undefined) return finite(t[keys[k]]); }
  return false;
}
function visibleFor(t, v) {
  var g = t.meta && t.meta.group;
  return v === '*' || g === undefined || g === null || g === v || (Array.isArray(g) && g.indexOf(v) >= 0);
}
function fmt(v) {
  if (typeof v === 'number' && Number.isInteger(v)) return String(v);
  if (typeof v === 'number') {
    if (!isFinite(v)) return '';
    return (Math.abs(v) >= 1e5 || (Math.abs(v) < 1e-3 && v !== 0)) ? v.toExponential(4) : String(+v.toPrecision(6));
  }
  return v == null ? '' : String(v);
}
function esc(v) { var d = document.createElement('span'); d.textContent = fmt(v); return d.innerHTML; }
function showDetail(did, i) {
  var el = document.getElementById(did);
  var d = JSON.parse(document.getElementById(did + '-data').textContent);
  var row = d.rows[i];
  if (row === undefined) { console.error('kneelab: no details for point ' + i + ' in ' + did); return; }
  var cells = [];
  for (var c = 0; c < d.columns.length; c++) {
    if (d.bars && c === d.bars.column) continue;
    cells.push('<tr><th>' + esc(d.columns[c]) + '</th><td>' + esc(row[c]) + '</td></tr>');
  }
  el.querySelector('.kl-detail-table').innerHTML = '<table class="kl-table">' + cells.join('') + '</table>';
  el.querySelector('.kl-detail-title').textContent = (d.titles ? d.titles[i] + ' ' : '') + '(' + (i + 1) + ' of ' + d.rows.length + ')';
  el.dataset.shown = String(i);
  if (!d.bars) return;
  var b = d.bars, vals = row[b.column], pos = [], txt = [];
  for (var k = 0; k < b.names.length; k++) {
    var lo = b.low[k], hi = b.high[k], v = vals[k];
    pos.push(b.log[k] ? (Math.log(v) - Math.log(lo)) / (Math.log(hi) - Math.log(lo)) : (v - lo) / (hi - lo));
    txt.push(b.names[k] + ' = ' + fmt(v) + ' (bounds ' + fmt(lo) + ' to ' + fmt(hi) + (b.log[k] ? ', log' : '') + ')');
  }
  Plotly.react(el.querySelector('.kl-detail-fig'),
    [{type: 'bar', x: b.names, y: pos, text: txt, hoverinfo: 'text', marker: {color: '#1f77b4'}, name: 'gains'}],
    {height: 300, margin: {l: 60, r: 20, t: 40, b: 60}, title: {text: b.title || 'gains within their bounds'},
     yaxis: {range: [0, 1], title: {text: 'place within the bounds (0 = low, 1 = high)'}}},
    {responsive: true, displaylogo: false});
}
var figs = document.querySelectorAll('.kl-fig');
for (var f = 0; f < figs.length; f++) { (function (div) {
  var spec = JSON.parse(document.getElementById(div.id + '-spec').textContent);
  if (!spec.data.length) console.error('kneelab: figure ' + div.id + ' has no trace');
  for (var t = 0; t < spec.data.length; t++) {
    if (!hasPoints(spec.data[t])) console.error('kneelab: empty trace ' + (spec.data[t].name || t) + ' in figure ' + div.id);
  }
  Plotly.newPlot(div, spec.data, spec.layout, {responsive: true, displaylogo: false});
  if (div.dataset.details) {
    div.on('plotly_click', function (ev) {
      var c = ev.points[0].customdata;
      if (Array.isArray(c)) c = c[0];
      if (c !== undefined && c !== null) showDetail(div.dataset.details, c);
    });
  }
})(figs[f]); }
var dets = document.querySelectorAll('.kl-details');
for (var d = 0; d < dets.length; d++) {
  var data = JSON.parse(document.getElementById(dets[d].id + '-data').textContent);
  if (data.start !== null && data.rows.length) showDetail(dets[d].id, data.start);
}
function apply(sel) {
  var v = sel.value, ids = sel.dataset.figs.split(',');
  for (var k = 0; k < ids.length; k++) {
    var gd = document.getElementById(ids[k]);
    if (!gd) { console.error('kneelab: a selector names no figure ' + ids[k]); continue; }
    Plotly.restyle(gd, {visible: gd.data.map(function (t) { return visibleFor(t, v); })});
  }
}
var sels = document.querySelectorAll('.kl-select');
for (var s = 0; s < sels.length; s++) { (function (sel) {
  sel.addEventListener('change', function () { apply(sel); });
  apply(sel);
})(sels[s]); }
document.body.dataset.ready = '1';
})();
"""


# ----------------------------------------------------------------------------------------------- traces
def line(x, y, name, group=None, color=None, dash=None, hover=None, **kw) -> dict:
    """A scatter line (thinned to :data:`MAX_POINTS`); ``group`` is what the page's selectors match."""
    x, y = thin(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    t = {"type": "scatter", "mode": "lines", "x": x, "y": y, "name": name, "line": {"width": 1.5}}
    if color:
        t["line"]["color"] = color
    if dash:
        t["line"]["dash"] = dash
    if group is not None:
        t["meta"] = {"group": group}
    if hover:
        t["hovertemplate"] = hover
    t.update(kw)
    return t


def band(x, lo, hi, name, group=None, color="rgba(120,120,120,0.25)") -> list[dict]:
    """A filled band between ``lo`` and ``hi`` (two traces, the second filling to the first)."""
    x = np.asarray(x, dtype=float)
    base = {"type": "scatter", "mode": "lines", "line": {"width": 0}, "hoverinfo": "skip", "showlegend": False}
    a = {**base, "x": x, "y": np.asarray(lo, dtype=float), "name": name + " (low)"}
    b = {**base, "x": x, "y": np.asarray(hi, dtype=float), "name": name, "fill": "tonexty", "fillcolor": color, "showlegend": True}
    for t in (a, b):
        t["legendgroup"] = f"band: {name}"  # the two edges shown and hidden together
        if group is not None:
            t["meta"] = {"group": group}
    return [a, b]


def _knee(q):
    return (q[:, 0] - q[:, 1]) * DEG


def _color(i: int) -> str:
    return COLORS[i % len(COLORS)]


def _sd_band(result, group=None) -> list[dict]:
    """The gait data's knee ±1 SD band against percent of the cycle, when the reference has one."""
    cyc = getattr(result.scenario.reference, "cycle", None)
    c = cyc() if cyc is not None else None
    if c is None or getattr(c, "theta_sd", None) is None:
        return []
    knee = (c.theta[:, 0] - c.theta[:, 1]) * DEG
    sd = c.theta_sd[:, 1] * DEG
    return band(c.percent, knee - sd, knee + sd, "gait data ±1 SD", group)


def _last_cycle(result):
    """(percent, mask of the last full cycle) for a gait run, else (None, None)."""
    pct = result.percent
    if pct is None:
        return None, None
    T = result.scenario.reference.cycle_period
    last = result.t >= result.t[-1] - T
    return pct, last


def cycle_traces(results: dict, group=None, colors: dict | None = None) -> tuple[list[dict], str]:
    """The knee of each run ({label: Result}) against the reference's, over the last gait cycle with
    the data's ±1 SD band (a gait reference), else against time; and the x axis title."""
    longest = max(results.values(), key=lambda r: len(r.t))
    pct, last = _last_cycle(longest)
    traces = []
    if pct is not None:
        traces += _sd_band(longest, group)
        x, xt = pct, "gait cycle [%] (0 = heel strike)"
    else:
        last = np.ones(len(longest.t), dtype=bool)
        x, xt = longest.t, "t [s]"
    o = np.argsort(x[last], kind="stable")
    traces.append(line(x[last][o], _knee(longest.q_ref)[last][o], "reference", group, "#000", "dash",
                       hover="reference %{y:.2f} deg<extra></extra>"))
    for i, (label, r) in enumerate(results.items()):
        name = label if r.success else f"{label} (diverged)"
        keep = last if len(r.t) == len(last) else np.ones(len(r.t), dtype=bool)
        xs = (r.percent if r.percent is not None else r.t)[keep]
        oo = np.argsort(xs, kind="stable")
        knee = _knee(r.q)[keep][oo]
        traces.append(line(xs[oo], knee, name, group, (colors or {}).get(label, _color(i)),
                           hover=f"{_html.escape(label)}: %{{y:.2f}} deg at %{{x:.1f}}<extra></extra>"))
    return traces, xt


def _fault_shapes(faults, t_end: float) -> tuple[list[dict], list[dict]]:
    """The faults as shaded windows over a time axis (layout shapes) and their labels (annotations)."""
    shapes, notes = [], []
    for f in faults:
        end = f.time + f.duration if f.duration > 0 else (t_end if f.type in ("drift", "stuck") else f.time)
        shapes.append({"type": "rect" if end > f.time else "line", "xref": "x", "yref": "paper", "x0": f.time, "x1": max(end, f.time),
                       "y0": 0, "y1": 1, "fillcolor": "rgba(255,165,0,0.18)", "line": {"color": "orange", "width": 1}, "layer": "below"})
        notes.append({"x": f.time, "xref": "x", "y": 1, "yref": "paper", "text": f"{f.type} (joint {f.joint})", "showarrow": False,
                      "xanchor": "left", "yanchor": "bottom", "font": {"size": 10, "color": "#b36b00"}})
    return shapes, notes


def _event_trace(events, y_of) -> dict | None:
    """The supervisor's events as markers at their times (hover: kind, joint, value, action)."""
    ev = list(events)[:MAX_EVENTS]
    if not ev:
        return None
    return {"type": "scatter", "mode": "markers", "name": "supervisor events", "x": [e.t for e in ev], "y": [y_of(e) for e in ev],
            "marker": {"symbol": "x", "size": 9, "color": "#b30000"},
            "text": [f"{e.kind}, joint {e.joint}, value {e.value:.4g}, {e.action}" for e in ev],
            "hovertemplate": "t %{x:.4g} s: %{text}<extra></extra>"}


# ----------------------------------------------------------------------------------------------- one run
def run_page(result, title: str, metrics_summary: dict | None = None, faults=(), events=(), timing: dict | None = None,
             log=None, kind: str = "simulate", provenance: dict | None = None) -> Page:
    """The :class:`Page` of ``report.html`` of ``kneelab simulate`` and ``kneelab run`` (each ``*_page``
    returns one: ``.write`` for an output folder's writer, ``.render()`` for a string): the joints against the reference
    (a selector for the joint), the knee over the gait cycle with the data's ±1 SD band, the torques,
    the faults' windows and the supervisor's events over every time trace, the metrics and the events
    as tables, and for ``run`` the loop's timing (``log``: its LoopLog, each tick's lateness)."""
    p = Page(title, kind, provenance)
    t = result.t
    p.note(f"{result.message}; {len(t)} logged samples, drawn at most {MAX_POINTS} per trace.")
    shapes, notes = _fault_shapes(faults, float(t[-1]) if len(t) else 0.0)
    ev = list(events)
    joints = ("thigh (link 1)", "knee joint (link 2)")
    data = []
    for j in range(2):
        g = joints[j]
        data.append(line(t, result.q_ref[:, j] * DEG, f"reference θ{j + 1}", g, _color(j), "dash"))
        data.append(line(t, result.q[:, j] * DEG, f"θ{j + 1}", g, _color(j), hover=f"θ{j + 1} %{{y:.3f}} deg at %{{x:.4g}} s<extra></extra>"))
    data.append(line(t, _knee(result.q), "knee flexion θ1 − θ2", "knee flexion", _color(2)))
    data.append(line(t, _knee(result.q_ref), "knee flexion reference", "knee flexion", _color(2), "dash"))
    et = _event_trace(ev, lambda e: 0.0)
    if et is not None:
        data.append(et)
    p.heading("Tracking")
    if faults:
        p.note("Shaded: the injected faults' windows; crosses: the supervisor's events (hover for kind, joint, value and action).")
    p.selector("joint", ["fig-joints"], list(joints) + ["knee flexion"], value=joints[0])
    p.figure("fig-joints", data, {"title": {"text": "joint angles against the reference"}, "xaxis": {"title": {"text": "t [s]"}},
                                  "yaxis": {"title": {"text": "angle [deg]"}}, "shapes": shapes, "annotations": notes})
    err = [line(t, (result.q[:, j] - result.q_ref[:, j]) * DEG, f"error θ{j + 1}", joints[j], _color(j)) for j in range(2)]
    p.selector("joint (errors)", ["fig-errors"], list(joints), value="*")
    p.figure("fig-errors", err, {"title": {"text": "tracking error"}, "xaxis": {"title": {"text": "t [s]"}},
                                 "yaxis": {"title": {"text": "error [deg]"}}, "shapes": shapes}, height=320)
    if result.percent is not None:
        cyc, xt = cycle_traces({result.scenario.name: result})
        p.figure("fig-cycle", cyc, {"title": {"text": "knee over the last gait cycle"}, "xaxis": {"title": {"text": xt}},
                                    "yaxis": {"title": {"text": "knee flexion θ1 − θ2 [deg]"}}})
    tau = [line(t, result.tau[:, j], f"τ{j + 1}", None, _color(j), hover=f"τ{j + 1} %{{y:.3f}} N m<extra></extra>") for j in range(2)]
    et = _event_trace(ev, lambda e: 0.0)
    if et is not None:
        tau.append(et)
    p.figure("fig-torque", tau, {"title": {"text": "control torque"}, "xaxis": {"title": {"text": "t [s]"}},
                                 "yaxis": {"title": {"text": "τ [N m]"}}, "shapes": shapes, "annotations": notes}, height=340)
    if timing is not None and log is not None and len(log.t):
        late = np.asarray(log.start) * 1e6
        p.heading("Loop timing")
        p.figure("fig-timing", [line(np.asarray(log.t), late, "start lateness", None, _color(4), hover="%{y:.1f} us<extra></extra>")],
                 {"title": {"text": "how late each tick started"}, "xaxis": {"title": {"text": "t [s]"}},
                  "yaxis": {"title": {"text": "lateness [µs]"}}}, height=300)
        p.table(["quantity", "value"], [[k, v] for k, v in timing.items()], "timing")
    if metrics_summary:
        p.heading("Metrics")
        p.table(["metric", "value"], [[k, _flat(v)] for k, v in metrics_summary.items() if k != "timing"])
    if faults:
        p.table(["type", "joint", "time [s]", "duration [s]", "magnitude"],
                [[f.type, f.joint, f.time, f.duration, f.magnitude] for f in faults], "faults injected")
    if ev:
        p.table(["t [s]", "kind", "joint", "value", "action"], [[e.t, e.kind, e.joint, e.value, e.action] for e in ev[:MAX_EVENTS]],
                f"supervisor events ({len(ev)}" + (f", the first {MAX_EVENTS} listed)" if len(ev) > MAX_EVENTS else ")"))
    return p


def _flat(v) -> str:
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x) for x in v)
    if isinstance(v, dict):
        return "; ".join(f"{k} {_flat(x)}" for k, x in v.items())
    return _fmt(v)


# ----------------------------------------------------------------------------------------------- reproduce
def reproduce_page(data: dict, report_md: str, provenance: dict | None = None) -> Page:
    """``report.html`` of ``kneelab reproduce``: Table III's runs (a selector for the controller and
    the controllers' form), the ABC's disturbance estimate, the open loop, and ``report.md``'s text
    and tables."""
    p = Page("kneelab reproduce: Table III", "reproduce", provenance)
    forms = {"per-link": data["per-link"]["results"], "vector": data["vector"]["results"]}
    names = {"bc": "BC (9/9/9/9)", "abc": "ABC (11/12/15/20)"}
    groups = [f"{names[c]}, {f}" for f in forms for c in names]
    p.heading("Table III's runs")
    p.note("q_d = 0.5 sin(t) rad on both links; drawn at most %d points per trace. Zoom with the mouse; "
           "ABC's dynamics are in the first 0.5 s." % MAX_POINTS)
    p.selector("controller", ["fig-position", "fig-error", "fig-torque"], groups, value=groups[0])
    pos, err, tau = [], [], []
    r0 = forms["per-link"]["bc"]
    for j in range(2):
        pos.append(line(r0.t, r0.q_ref[:, j] * DEG, f"desired θ{j + 1}", None, "#000", "dash", xaxis=f"x{j + 1}" if j else "x",
                        yaxis=f"y{j + 1}" if j else "y"))
    i = 0
    for f, res in forms.items():
        for c, label in names.items():
            g = f"{label}, {f}"
            r = res[c]
            for j in range(2):
                ax = {"xaxis": f"x{j + 1}" if j else "x", "yaxis": f"y{j + 1}" if j else "y"}
                pos.append(line(r.t, r.q[:, j] * DEG, f"{g}: θ{j + 1}", g, _color(i), showlegend=j == 0, **ax))
                err.append(line(r.t, (r.q[:, j] - r.q_ref[:, j]) * DEG, f"{g}: e{j + 1}", g, _color(i), showlegend=j == 0, **ax))
                tau.append(line(r.t, r.tau[:, j], f"{g}: τ{j + 1}", g, _color(i), showlegend=j == 0, **ax))
            i += 1
    two = {"grid": {"rows": 2, "columns": 1, "pattern": "independent"}, "xaxis2": {"title": {"text": "t [s]"}, "matches": "x"}}
    p.figure("fig-position", pos, {**two, "title": {"text": "position tracking (top: link 1, bottom: link 2)"},
                                   "yaxis": {"title": {"text": "θ1 [deg]"}}, "yaxis2": {"title": {"text": "θ2 [deg]"}}}, height=560)
    p.figure("fig-error", err, {**two, "title": {"text": "position error"}, "yaxis": {"title": {"text": "e1 [deg]"}},
                                "yaxis2": {"title": {"text": "e2 [deg]"}}}, height=560)
    p.figure("fig-torque", tau, {**two, "title": {"text": "control torque"}, "yaxis": {"title": {"text": "τ1 [N m]"}},
                                 "yaxis2": {"title": {"text": "τ2 [N m]"}}}, height=560)
    abc = forms["per-link"]["abc"]
    est = []
    for j in range(2):
        est.append(line(abc.t, abc.disturbance[:, j], f"true F{j + 1}", None, _color(j), "dash"))
        est.append(line(abc.t, abc.estimate[:, j], f"estimate F̂{j + 1}", None, _color(j)))
    p.figure("fig-estimate", est, {"title": {"text": "ABC (per-link): disturbance estimate against the true load"},
                                   "xaxis": {"title": {"text": "t [s]"}}, "yaxis": {"title": {"text": "disturbance torque F [N m]"}}}, height=360)
    up, down = data["open_loop_up"], data["open_loop_down"]
    ol = []
    for j in range(2):
        ol.append(line(up.t, up.q[:, j] * DEG, f'θ{j + 1}, gravity="up" (paper)', None, _color(j)))
        ol.append(line(down.t, down.q[:, j] * DEG, f'θ{j + 1}, gravity="down" (hanging)', None, _color(j), "dot"))
    p.figure("fig-open-loop", ol, {"title": {"text": "open loop from 10 deg (τ = 0)"}, "xaxis": {"title": {"text": "t [s]"}},
                                   "yaxis": {"title": {"text": "θ [deg]"}}}, height=360)
    p.markdown(report_md)
    return p


# ----------------------------------------------------------------------------------------------- compare
BOX_METRICS = (("rms_knee_deg", "knee RMS error [deg]"), ("rms_torque_Nm", "RMS torque [N m]"),
               ("rms_torque_rate_Nm_s", "RMS torque rate [N m/s]"))


def compare_page(name: str, report_md: str, runs: list[dict], tracked: dict, parts=(), provenance: dict | None = None) -> Page:
    """``report.html`` of ``kneelab compare`` (and of ``kneelab benchmark``'s held-out runs): the
    knee over the gait cycle of each controller on each scenario's nominal plant with the data's
    ±1 SD band (``tracked`` = {scenario: {controller: Result}}, the runs compare draws), every
    Monte Carlo run's metrics as points over box plots (``runs``: runs.csv's rows; a click shows
    the run's seed, drawn plant and metrics), a selector for the scenario, and report.md. ``parts``:
    callables that add more sections to the page (the benchmark's tuning)."""
    p = Page(f"kneelab compare: {name}", "compare", provenance)
    scen = list(tracked) or sorted({r["scenario"] for r in runs})
    ctrls = list(dict.fromkeys(r["controller"] for r in runs))
    colors = {c: _color(i) for i, c in enumerate(ctrls)}
    p.heading("Tracking on the nominal plant")
    figs = ["fig-cycle"] + [f"fig-box-{m}" for m, _ in BOX_METRICS]
    p.selector("scenario (plant)", figs, scen, value=scen[0] if scen else None, all_option=False)
    cyc, xt = [], "t [s]"
    for s in scen:
        tr, xt = cycle_traces(tracked[s], group=s, colors=colors) if tracked.get(s) else ([], xt)
        cyc += tr
    p.figure("fig-cycle", cyc, {"title": {"text": "knee flexion, each controller on the scenario's nominal plant"},
                                "xaxis": {"title": {"text": xt}}, "yaxis": {"title": {"text": "knee flexion θ1 − θ2 [deg]"}}}, height=460)
    p.heading("Every Monte Carlo run")
    p.note("Each point is one run (diverged runs are left out and counted in the legend); click a point for its seed, drawn plant and metrics.")
    cols = list(runs[0]) if runs else []
    rows = [[r[c] for c in cols] for r in runs]
    for metric, label in BOX_METRICS:
        data = []
        for s in scen:
            for c in ctrls:
                idx = [i for i, r in enumerate(runs) if r["scenario"] == s and r["controller"] == c]
                ok = [i for i in idx if runs[i]["status"] == "ok" and math.isfinite(runs[i][metric])]
                if not idx:
                    continue
                n_div = len(idx) - len(ok)
                nm = f"{c} (n = {len(ok)}" + (f", {n_div} diverged)" if n_div else ")")
                if not ok:  # every run diverged: a marker at zero says so instead of an empty box
                    data.append({"type": "scatter", "mode": "markers+text", "x": [c], "y": [0.0], "text": ["all runs diverged"],
                                 "name": nm, "marker": {"symbol": "x", "color": colors[c]}, "meta": {"group": s}})
                    continue
                data.append({"type": "box", "x": [c] * len(ok), "y": [runs[i][metric] for i in ok], "name": nm, "customdata": ok,
                             "boxpoints": "all", "hoveron": "points", "jitter": 0.4, "pointpos": 0, "marker": {"color": colors[c], "size": 5},
                             "text": [f"run {runs[i]['run']}, seed {runs[i]['seed']}" for i in ok],
                             "hovertemplate": "%{text}: %{y:.4g}<extra>" + _html.escape(c) + "</extra>",
                             "meta": {"group": s}})
        p.figure(f"fig-box-{metric}", data, {"title": {"text": label}, "yaxis": {"title": {"text": label}}, "showlegend": True},
                 details="det-run", height=380)
    p.details("det-run", cols, rows, start=0 if rows else None, prompt="Click a run's point to show it here.",
              titles=[f"{r['controller']} on {r['scenario']}, run {r['run']} (seed {r['seed']}, {r['status']})" for r in runs])
    for part in parts:
        part(p)
    p.markdown(report_md)
    return p


# ----------------------------------------------------------------------------------------------- tune
def _bars(bounds, column: int, title: str) -> dict:
    return {"column": column, "names": [b["name"] for b in bounds], "low": [b["low"] for b in bounds],
            "high": [b["high"] for b in bounds], "log": [b["scale"] == "log" for b in bounds], "title": title}


def tune_sections(p: Page, summary: dict, evals, curves: dict, pareto: dict | None, prefix: str = "", part_names=()) -> None:
    """Add a tuning's figures to ``p``: the convergence (median best-so-far with its min-max band
    over the seeds, the start's cost, and every evaluation as a point; a selector for the
    optimizer), the Pareto front over every stable evaluation (when there are objectives), and the
    details block that a click on an evaluation fills with its gains within their bounds and its
    cost. ``evals``: the log's rows ``(optimizer, seed, index, generation, x, cost, *parts, diverged)``."""
    names = list(curves)
    bounds = summary["bounds"]
    did = f"det-eval{prefix}"
    cols = ["optimizer", "seed", "evaluation", "generation", "cost", *part_names, "diverged", "gains"]
    rows = [[e[0], int(e[1]), int(e[2]), int(e[3]), float(e[5]), *map(float, e[6:-1]), int(e[-1]),
             [float(v) for v in e[4]]] for e in evals]
    where = {(r[0], r[1], r[2]): i for i, r in enumerate(rows)}
    b = summary["best"]
    best_i = next((i for i, r in enumerate(rows) if r[0] == b["optimizer"] and r[1] == b["seed"] and r[4] == b["cost"]), 0)
    conv = []
    for k, n in enumerate(names):
        c = np.asarray(curves[n], dtype=float)
        c = np.where(np.isfinite(c), c, np.nan)
        ev = np.arange(1, c.shape[1] + 1)
        with warnings.catch_warnings():  # a column where every seed diverged so far: NaN, drawn as a gap
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, mid, hi = np.nanmin(c, axis=0), np.nanmedian(c, axis=0), np.nanmax(c, axis=0)
        if c.shape[0] > 1:
            conv += band(ev, lo, hi, f"{n}: min-max over {c.shape[0]} seeds", n, f"rgba({60 + 40 * k},{100 + 20 * k},200,0.18)")
        conv.append(line(ev, mid, f"{n}: median best so far", n, _color(k),
                         hover=f"{n}: %{{y:.5g}} after %{{x}} evaluations<extra></extra>"))
        pts = [i for i, r in enumerate(rows) if r[0] == n and math.isfinite(r[4])]
        conv.append({"type": "scattergl" if len(pts) > 3000 else "scatter", "mode": "markers", "name": f"{n}: every evaluation",
                     "x": [rows[i][2] + 1 for i in pts], "y": [rows[i][4] for i in pts], "customdata": pts,
                     "marker": {"size": 4, "color": _color(k), "opacity": 0.35},
                     "text": [f"seed {rows[i][1]}, evaluation {rows[i][2]}" for i in pts],
                     "hovertemplate": "%{text}: cost %{y:.5g}<extra>" + _html.escape(n) + "</extra>", "meta": {"group": n}})
    start = summary["start"]["cost"]
    positive = all(r[4] > 0 for r in rows if math.isfinite(r[4])) and start > 0
    x_end = max((np.asarray(c).shape[1] for c in curves.values()), default=1)
    conv.append(line([1, x_end], [start, start], f"start gains' cost {start:.4g}", None, "#555", "dot"))
    conv.append({"type": "scatter", "mode": "markers", "name": f"best: {b['optimizer']} seed {b['seed']}",
                 "x": [rows[best_i][2] + 1] if rows else [], "y": [b["cost"]], "customdata": [best_i],
                 "marker": {"symbol": "star", "size": 14, "color": "#e6ab02", "line": {"color": "#000", "width": 1}}})
    ttl = "convergence: best cost so far" + (f" ({prefix.strip('-')})" if prefix else "")
    lay = {"title": {"text": ttl}, "xaxis": {"title": {"text": "evaluations"}},
           "yaxis": {"title": {"text": "cost"}, "type": "log" if positive else "linear"}}
    if not positive:
        lay["yaxis"].pop("type")
    if len(names) > 1:
        p.selector("optimizer", [f"fig-convergence{prefix}"], names, value="*")
    p.figure(f"fig-convergence{prefix}", conv, lay, details=did, height=460)
    quantities = ["cost", *part_names]
    ev_traces = []
    for q, name in enumerate(quantities):
        for k, n in enumerate(names):
            pts = [i for i, r in enumerate(rows) if r[0] == n and math.isfinite(r[4 + q])]
            if not pts:
                continue
            ev_traces.append({"type": "scatter", "mode": "markers", "name": f"{n}: {name}", "x": [rows[i][2] + 1 for i in pts],
                              "y": [rows[i][4 + q] for i in pts], "customdata": pts, "marker": {"size": 5, "color": _color(k)},
                              "text": [f"seed {rows[i][1]}, evaluation {rows[i][2]}" for i in pts],
                              "hovertemplate": "%{text}: " + name + " %{y:.5g}<extra></extra>", "meta": {"group": name}})
    p.selector("quantity", [f"fig-evaluations{prefix}"], quantities, value="cost", all_option=False)
    p.figure(f"fig-evaluations{prefix}", ev_traces, {"title": {"text": "every evaluation: its cost or one part of it (the training runs' mean)"},
                                                     "xaxis": {"title": {"text": "evaluation (per seed)"}},
                                                     "yaxis": {"title": {"text": "value"}}}, details=did, height=380)
    if pareto is not None and pareto.get("rows"):
        objs = list(pareto["objectives"])
        if len(objs) >= 2:
            ci = [list(part_names).index(o) for o in objs[:2]]
            stable = [i for i, r in enumerate(rows) if r[5 + len(part_names)] == 0 and all(math.isfinite(r[5 + c]) for c in ci)]
            front = [where[(r[0], int(r[1]), int(r[2]))] for r in pareto["rows"] if (r[0], int(r[1]), int(r[2])) in where]
            front.sort(key=lambda i: rows[i][5 + ci[0]])
            pd = [{"type": "scatter", "mode": "markers", "name": "every stable evaluation", "x": [rows[i][5 + ci[0]] for i in stable],
                   "y": [rows[i][5 + ci[1]] for i in stable], "customdata": stable, "marker": {"size": 4, "color": "#aaa"}},
                  {"type": "scatter", "mode": "lines+markers", "name": f"Pareto front ({len(front)})", "x": [rows[i][5 + ci[0]] for i in front],
                   "y": [rows[i][5 + ci[1]] for i in front], "customdata": front, "marker": {"size": 8, "color": _color(1)}}]
            ch = pareto.get("chosen")
            if ch is not None and (ch["optimizer"], int(ch["seed"]), int(ch["index"])) in where:
                k = where[(ch["optimizer"], int(ch["seed"]), int(ch["index"]))]
                best_i = k
                pd.append({"type": "scatter", "mode": "markers", "name": "chosen", "x": [rows[k][5 + ci[0]]], "y": [rows[k][5 + ci[1]]],
                           "customdata": [k], "marker": {"symbol": "star", "size": 16, "color": "#e6ab02", "line": {"color": "#000", "width": 1}}})
            p.note("Click a point of the front (or of the convergence plot) to show that evaluation's gains and cost.")
            p.figure(f"fig-pareto{prefix}", pd, {"title": {"text": "Pareto front" + (f" ({prefix.strip('-')})" if prefix else "")},
                                                   "xaxis": {"title": {"text": objs[0]}}, "yaxis": {"title": {"text": objs[1]}}},
                     details=did, height=440)
    p.details(did, cols, rows, bars=_bars(bounds, len(cols) - 1, "the evaluation's gains within their bounds"), start=best_i if rows else None,
              prompt="Click an evaluation to show its gains here.",
              titles=[f"{r[0]} seed {r[1]}, evaluation {r[2]}: cost {r[4]:.5g}" + (" (diverged)" if r[-2] else "") for r in rows])


def tune_page(summary: dict, evals, curves: dict, pareto: dict | None, report_md: str, part_names=(), provenance: dict | None = None) -> Page:
    """``report.html`` of ``kneelab tune``: :func:`tune_sections`, the start and best gains, and report.md."""
    p = Page(f"kneelab tune: {summary['controller']}", "tune", provenance)
    p.heading("Convergence")
    tune_sections(p, summary, evals, curves, pareto, part_names=part_names)
    p.table(["gain", "start", "best", "low", "high", "scale"],
            [[b["name"], summary["start"]["gains"][b["name"]], summary["best"]["gains"][b["name"]], b["low"], b["high"], b["scale"]]
             for b in summary["bounds"]], "gains")
    p.markdown(report_md)
    return p


def benchmark_part(bench, summaries: dict, dirs: dict):
    """A :func:`compare_page` part for ``kneelab benchmark``: each controller's given and tuned gains
    within their bounds (a selector for the controller), and with objectives each controller's
    Pareto front from its ``tune/<label>/pareto.csv`` (a click shows the point's gains)."""
    import csv

    def add(p: Page) -> None:
        p.heading("How the controllers were tuned")
        labels = [lb for lb, _ in bench.problems]
        data = []
        for k, (label, _problem) in enumerate(bench.problems):
            s = summaries[label]
            for which, dash in (("start", "given"), ("best", "tuned")):
                pos = []
                for b in s["bounds"]:
                    v, lo, hi = s[which]["gains"][b["name"]], b["low"], b["high"]
                    pos.append(math.log(v / lo) / math.log(hi / lo) if b["scale"] == "log" else (v - lo) / (hi - lo))
                data.append({"type": "bar", "name": f"{label} {dash}", "x": [b["name"] for b in s["bounds"]], "y": pos,
                             "text": [f"{b['name']} = {s[which]['gains'][b['name']]:.4g}" for b in s["bounds"]],
                             "marker": {"color": _color(2 * k + (which == "best"))}, "meta": {"group": label}})
        p.selector("controller", ["fig-gains"], labels, value=labels[0])
        p.figure("fig-gains", data, {"title": {"text": "given and tuned gains, each at its place within its bounds"}, "barmode": "group",
                                     "yaxis": {"title": {"text": "0 = low bound, 1 = high bound"}, "range": [0, 1]}}, height=380)
        fronts, cols_rows, bounds0 = [], [], None
        for k, (label, problem) in enumerate(bench.problems):
            path = dirs[label] / "pareto.csv"
            if not problem.objectives or not path.is_file():
                continue
            with open(path, newline="") as fh:
                rs = list(csv.DictReader(fh))
            objs = list(problem.objectives)[:2]
            if len(objs) < 2 or not rs:
                continue
            names = problem.space.names
            start = len(cols_rows)
            for r in rs:
                cols_rows.append([label, r["optimizer"], int(r["seed"]), int(r["index"]), float(r["cost"]), int(r["chosen"]),
                                  [float(r[n]) for n in names]])
            idx = list(range(start, len(cols_rows)))
            idx.sort(key=lambda i, rs=rs, start=start: float(rs[i - start][objs[0]]))
            fronts.append({"type": "scatter", "mode": "lines+markers", "name": label, "customdata": idx,
                           "x": [float(rs[i - start][objs[0]]) for i in idx], "y": [float(rs[i - start][objs[1]]) for i in idx],
                           "marker": {"size": [14 if rs[i - start]["chosen"] == "1" else 7 for i in idx], "color": _color(k)}})
            bounds0 = bounds0 or summaries[label]["bounds"]
            axes = objs
        if fronts:
            same = all(summaries[lb]["bounds"] == bounds0 for lb in labels if lb in summaries)
            p.note("Each controller's Pareto front on the training runs (the large marker: the chosen point); click a point for its gains.")
            p.figure("fig-fronts", fronts, {"title": {"text": "Pareto fronts"}, "xaxis": {"title": {"text": axes[0]}},
                                            "yaxis": {"title": {"text": axes[1]}}}, details="det-front", height=420)
            p.details("det-front", ["controller", "optimizer", "seed", "evaluation", "cost", "chosen", "gains"], cols_rows,
                      bars=_bars(bounds0, 6, "the point's gains within the first controller's bounds") if same else None,
                      start=0)
    return add


# ----------------------------------------------------------------------------------------------- stability map
def stability_page(name: str, rows, gamma=None, provenance: dict | None = None) -> Page:
    """``report.html`` of ``kneelab stability-map``: the largest stable factor on γ against the
    control rate and, when the controller has an adaptation gain ``gamma`` (per joint), the absolute
    γ it gives (a selector between them), and the table."""
    p = Page(f"kneelab stability-map: {name}", "stability-map", provenance)
    rates = [float(r) for r, _ in rows]
    fac = [float(g) for _, g in rows]
    opts = ["factor on the scenario's γ"]
    data = [{"type": "scatter", "mode": "lines+markers", "name": opts[0], "x": rates, "y": fac, "meta": {"group": opts[0]},
             "hovertemplate": "%{x:g} Hz: factor %{y:.4g}<extra></extra>"}]
    head, table = ["control rate [Hz]", "largest stable factor on γ"], [[r, g] for r, g in zip(rates, fac, strict=True)]
    if gamma is not None:
        gamma = np.atleast_1d(np.asarray(gamma, dtype=float))
        for j, g0 in enumerate(gamma):
            nm = f"absolute γ{j + 1} (scenario's {g0:g})"
            opts.append(nm)
            data.append({"type": "scatter", "mode": "lines+markers", "name": nm, "x": rates, "y": [f * g0 for f in fac],
                         "meta": {"group": nm}, "marker": {"color": _color(j + 1)}, "hovertemplate": "%{x:g} Hz: γ %{y:.4g}<extra></extra>"})
            head.append(f"largest stable γ{j + 1}")
        table = [[r, f, *(f * g for g in gamma)] for r, f in zip(rates, fac, strict=True)]
    p.heading("The sampled adaptation loop")
    p.selector("show", ["fig-stability"], opts, value=opts[0])
    p.figure("fig-stability", data, {"title": {"text": f"{name}: largest stable adaptation gain against the control rate"},
                                     "xaxis": {"title": {"text": "control rate [Hz]"}, "type": "log"},
                                     "yaxis": {"title": {"text": "largest stable value"}}})
    p.table(head, table)
    return p
