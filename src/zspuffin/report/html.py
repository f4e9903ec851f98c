"""A self-contained HTML report of a ``zspuffin reproduce`` run.

One file: inline CSS, the figures embedded as base64 ``data:`` URIs, no script and no
reference to anything outside it, so that it opens offline and can be mailed as it is.
"""

from __future__ import annotations

import base64
from html import escape
from pathlib import Path

from .formatting import fmt

CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto; max-width: 70em;
       padding: 0 1em; color: #1d1d1f; line-height: 1.45; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.25em; margin-top: 1.8em;
     border-bottom: 1px solid #ccc; padding-bottom: 0.2em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #d0d0d0; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; } td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.failed td { background: #fde8e8; } .kind-calibration { color: #8a4b00; font-weight: 600; }
.kind-prediction { color: #0b5394; } .kind-check { color: #555; } .kind-unsteady { color: #b00020; }
.note { color: #555; font-size: 0.9em; } .bad { color: #b00020; font-weight: 600; } .good { color: #1b7f3b; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; } code { font-size: 0.95em; }
"""

KIND_TEXT = {
    "calibration": "calibration target (a parameter was fitted to it, or is to be)",
    "prediction": "prediction (nothing was adjusted towards a paper figure)",
    "check": "check (physics or controller sanity, no paper figure)",
    "unsteady": "unsteady: the run drifted through its steady part (see its steadiness), so the figure describes a "
                "drift, not a prediction",
}

FIGURE_CAPTIONS = {
    "fig6_cpg_outputs": "Outputs theta_1..3 of the three CPG oscillators in the cpg-transitions run, the gait "
                        "switches dashed and named (in the style of the paper's Fig. 6).",
    "fig9_swimming_attitude": "Pitch and roll (ZXY Euler angles, positive pitch nose-down; left axis) and yaw rate "
                              "about the vertical (right axis) of the four flapping swimming tests, one panel each; "
                              "the dotted line marks the start of the steady part the metrics use (in the style of "
                              "the paper's Fig. 9).",
}


def _fmt(v) -> str:
    """The printed table's value (``formatting.fmt``), escaped; an en dash for none."""
    return "&ndash;" if v is None else escape(fmt(v))


def data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _table(head, rows, classes=None) -> str:
    out = ["<table><thead><tr>", *(f"<th>{escape(h)}</th>" for h in head), "</tr></thead><tbody>"]
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        out.append(f"<tr{cls}>" + "".join(row) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _td(text, num=False, cls=None) -> str:
    c = " ".join(x for x in ("num" if num else None, cls) if x)
    return f'<td class="{c}">{text}</td>' if c else f"<td>{text}</td>"


def _steadiness_text(st) -> str:
    if st is None:
        return ""
    return (f"; {'steady' if st['steady'] else 'UNSTEADY'}: over the window the fitted drifts change the pitch by "
            f"{st['pitch_change_deg']:+.2f} deg, the depth by {st['depth_change_m']:+.3f} m and the speed by "
            f"{100 * st['speed_change_fraction']:+.1f} % (limits {st['limits']['pitch_change_deg']:g} deg, "
            f"{st['limits']['depth_change_m']:g} m, {100 * st['limits']['speed_change_fraction']:g} %)")


def _results_section(results) -> str:
    rows, classes = [], []
    for name, ex in results["experiments"].items():
        items = list(ex["table"].items()) or [("-", "-")]
        for j, (metric, kind) in enumerate(items):
            first = j == 0
            rows.append([
                _td(f"<b>{escape(name)}</b>" if first else ""),
                _td(f"<code>{escape(metric)}</code>"),
                _td(_fmt(ex["metrics"].get(metric)), num=True),
                _td(_fmt(ex["measured"].get(metric)), num=True),
                _td(escape(kind), cls=f"kind-{kind}"),
                _td(escape(ex["computed_over"] + _steadiness_text(ex.get("steadiness"))) if first else "", cls="note"),
                _td(escape(ex["status"]) if first else "", cls=None if ex["status"] == "ok" else "bad"),
            ])
            classes.append(None if ex["status"] == "ok" else "failed")
    none_means = results["run"].get("none_means", {})
    legend = "".join(f"<li><b>{escape(k)}</b>: {escape(v)}</li>" for k, v in KIND_TEXT.items())
    nones = "".join(f"<li><code>{escape(k)}</code>: {escape(v)}</li>" for k, v in none_means.items())
    return (
        "<h2>Results</h2>"
        "<p>Simulated figures of each experiment; <i>measured</i> only where the paper gives a figure, which it "
        "does for the two calibration figures only (the others it withholds on purpose). Every metric of every "
        "scenario is in <code>results.json</code> and in the scenario's <code>summary.json</code>.</p>"
        + _table(["experiment", "metric", "simulated", "measured", "kind", "computed over", "status"], rows, classes)
        + f"<p class='note'>Kinds:</p><ul class='note'>{legend}</ul>"
        + (f"<p class='note'>A dash for a simulated value means:</p><ul class='note'>{nones}</ul>" if nones else ""))


def _calibration_section(cal) -> str:
    parts = ["<h2>Calibration</h2>",
             (f"<p>Vehicle file: <code>{escape(str(cal.get('vehicle')))}</code>. Status: "
              f"<span class='{'good' if cal.get('calibrated') else 'bad'}'>{escape(cal.get('status', '?'))}</span>.</p>")]
    if cal.get("note"):
        parts.append(f"<p class='note'>{escape(cal['note'])}</p>")
    if cal.get("note_duration"):
        parts.append(f"<p class='bad'>{escape(cal['note_duration'])} ({cal.get('duration_override_s')} s).</p>")
    rec = cal.get("record") or {}
    if rec:
        parts.append(_table(["record", "value"], [[_td(escape(k)), _td(escape(str(v)))] for k, v in rec.items()]))
    prm = [[_td(f"<code>{escape(n)}</code>"), _td(f"<code>{escape(str(p.get('path')))}</code>"),
            _td(_fmt(p.get("value")), num=True), _td(escape(str(p.get("source")))),
            _td(escape(f"{p['bounds'][0]:g} .. {p['bounds'][1]:g}") if p.get("bounds") else ""),
            _td(escape(str(p.get("note") or "")), cls="note")] for n, p in (cal.get("parameters") or {}).items()]
    if prm:
        parts.append("<p>Calibration parameters (the only ones that may be fitted to the paper's figures), as the "
                     "vehicle file has them:</p>")
        parts.append(_table(["parameter", "vehicle-file path", "value", "source", "bounds", "note"], prm))
    steady_text = {True: "steady", False: "UNSTEADY", None: "&ndash;"}
    tg = [[_td(f"<code>{escape(t['name'])}</code>"), _td(escape(f"{t['scenario']} {t['metric']}")),
           _td(_fmt(t.get("value")) + " " + escape(str(t.get("unit") or "")), num=True),
           _td(escape(str(t.get("source") or ""))),
           _td(_fmt(t.get("simulated")), num=True),
           _td(f"{t['residual']:+.1%}" if isinstance(t.get("residual"), (int, float)) else
               ("&ndash;" if t.get("ran") else "not run"), num=True),
           _td(steady_text[t.get("steady")], cls=None if t.get("steady") is not False else "bad")]
          for t in (cal.get("targets") or [])]
    if tg:
        parts.append("<p>Targets (the figures the parameters were fitted to) and this run's residual, "
                     "(simulated &minus; measured) / measured:</p>")
        parts.append(_table(["target", "scenario and metric", "measured", "source", "simulated", "residual",
                             "run"], tg))
    return "".join(parts)


def _trim_section(results) -> str:
    rows = []
    for r in results.get("trim") or []:
        if r.get("trimmable"):
            rows.append([_td(_fmt(r["airspeed_mps"]), num=True), _td(_fmt(r["aoa_deg"]), num=True),
                         _td(_fmt(r["pitch_deg"]), num=True), _td(_fmt(r["throttle"]), num=True),
                         _td(_fmt(r["elevator_deg"]), num=True), _td(_fmt(r.get("rotor_speed_rpm")), num=True),
                         _td("yes")])
        else:
            rows.append([_td(_fmt(r["airspeed_mps"]), num=True)] + [_td("&ndash;", num=True)] * 5 +
                        [_td(f"no (residual {_fmt(r.get('residual'))})", cls="bad")])
    status = results["run"].get("trim_status", "ok")
    text = ("<h2>Level-flight trim</h2><p>Steady, straight, level flight in calm air, rotors untilted: angle of "
            "attack, pitch (ZXY, positive nose-down), throttle and W3 (elevator) angle at each airspeed; "
            "predictions.</p>")
    if status != "ok":
        text += f"<p class='bad'>{escape(status)}</p>"
    if not rows:
        return text + "<p>No trim speeds were run.</p>"
    return text + _table(["airspeed m/s", "aoa deg", "pitch deg", "throttle", "elevator deg", "rotor rpm",
                          "trimmable"], rows)


def _figures_section(results, base: Path) -> str:
    figs = results["run"].get("figures") or {}
    if not figs:
        return "<h2>Figures</h2><p>No figures (their scenarios were not run or failed).</p>"
    parts = ["<h2>Figures</h2>"]
    for key, rel in figs.items():
        parts.append(f'<figure><img alt="{escape(key)}" src="{data_uri(base / rel)}">'
                     f"<figcaption>{escape(FIGURE_CAPTIONS.get(key, key))}</figcaption></figure>")
    return "".join(parts)


def _timing_section(results) -> str:
    timing = results["run"]["timing"]
    rows = [[_td(escape(n)), _td(_fmt(ex.get("sim_time_s")), num=True), _td(f"{ex['run_time_s']:.2f}", num=True),
             _td(f"{ex['outputs_time_s']:.2f}", num=True)]
            for n, ex in results["experiments"].items()]
    for label, key in (("trim sweep", "trim_s"), (f"all of the above, {timing.get('workers', 1)} at a time", "simulate_s"),
                       ("figures", "figures_s"), ("import and set-up", "setup_s")):
        rows.append([_td(label), _td(""), _td(f"{timing[key]:.2f}", num=True), _td("")])
    rows.append([_td("<b>total</b> (before writing this report)"), _td(""),
                 _td(f"<b>{timing['total_s']:.2f}</b>", num=True), _td("")])
    return ("<h2>Wall time</h2><p>Seconds of wall-clock time, JAX compilation included (one process; a warm "
            "persistent compilation cache shortens it). <i>Simulation</i> is the scenario's run and metrics; "
            "<i>outputs</i> (its CSV, summary and plots) are written on a second thread while the next scenario "
            "simulates, and the scenarios and the trim sweep run two at a time (one family of scenarios that share a compilation after "
            "the other on each worker), so the total is less than the sum of the rows.</p>"
            + _table(["step", "simulated s", "wall s", "outputs s (background)"], rows))


def _run_section(results) -> str:
    run = results["run"]
    m, v = run["machine"], run["versions"]
    items = [("date", run["date"]), ("machine", f"{m['platform']}, {m['cpu_count']} CPUs"),
             ("zspuffin", v["zspuffin"] + (f" (git {run['git_commit']})" if run.get("git_commit") else "")),
             ("JAX", f"{v['jax']} (jaxlib {v['jaxlib']})"), ("NumPy", v["numpy"]), ("Python", v["python"]),
             ("vehicle", run["vehicle"])]
    if run.get("duration_override_s") is not None:
        items.append(("duration", f"every scenario shortened to {run['duration_override_s']} s (a test run)"))
    text = "<table>" + "".join(f"<tr><th>{escape(k)}</th><td>{escape(str(x))}</td></tr>" for k, x in items) + "</table>"
    if run.get("problems"):
        text += "<p class='bad'>Problems:</p><ul>" + "".join(f"<li>{escape(p)}</li>" for p in run["problems"]) + "</ul>"
    else:
        text += "<p class='good'>Every scenario ran to the end.</p>"
    return text


def render(results: dict, base: Path) -> str:
    """The report as one HTML string; figure paths in ``results`` are relative to ``base``."""
    body = "".join([
        "<h1>ZS-Puffin: reproduction of the paper's experiments</h1>",
        ("<p class='note'>Written by <code>zspuffin reproduce</code>. The simulated figures come from the model; "
         "the measured ones from the paper's two calibration figures only.</p>"),
        _run_section(results), _results_section(results), _calibration_section(results.get("calibration") or {}),
        _figures_section(results, Path(base)), _trim_section(results), _timing_section(results),
    ])
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>ZS-Puffin reproduction report</title><style>{CSS}</style></head><body>{body}</body></html>\n")


def write_report(path: Path, results: dict, base: Path | None = None) -> Path:
    path = Path(path)
    path.write_text(render(results, path.parent if base is None else base), encoding="utf-8")
    return path
