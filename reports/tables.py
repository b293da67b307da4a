"""The report's HTML tables: the header, the run table with its badges, verdicts, control, joint support,
versions, machine, convergence.

A budget key ending in ``_min`` is a lower bound on the metric named without the suffix (:func:`_budget_text`).
"""
from __future__ import annotations

import json
from typing import NamedTuple

from redham.harness.metrics import METRICS, metric_label

from .fmt import _e, _finite, _g3, _gn, _order_one, _sci
from .load import _control_info, _designed_rate, _fit_window
from .runs import _Palette, engine_order_key, sorted_runs, study_order_key


def _badge(text: str, kind: str, title: str = "") -> str:
    t = f' title="{_e(title)}"' if title else ""
    return f'<span class="badge {kind}"{t}>{_e(text)}</span>'


def _status_badge(status) -> str:
    s = str(status)
    return _badge(s, {"ok": "good", "unsupported": "neutral", "failed": "bad"}.get(s, "neutral"))


MIN_SUFFIX = "_min"        # a budget key ending so is a LOWER bound on the metric named without it


class _Bound(NamedTuple):
    label: str             # readable, without its unit
    unit: str
    metric: str            # the metric of runs[].metrics it bounds
    order_one: bool = False
    note: str = ""         # said after the bound


# Budget keys that are not metrics of the registry (harness/metrics.py METRICS): those of `redham validate`
# (harness/validate.py assess).  Today's is the limit test's one bound; folders written before it hold the
# two-point test's, within budget when EITHER held: the COM error at the reference's round-off level, or
# convergence at the nominal order from dt to dt/2.
VALIDATE_BOUNDS = {
    "limit_distance_m": _Bound("distance of the dt → 0 limit (Richardson, from dt, dt/2, dt/4) from the "
                               "reference", "m", "limit_distance_m",
                               note="3 x its next-order estimate + 100 x the floor"),
    "com_error_floor_m": _Bound("COM error vs reference", "m", "com_error_max_m", note="the reference's round-off level"),
    "pose_error_floor_m": _Bound("pose error vs reference (COM, and orientation x the radius of gyration)", "m",
                                 "pose_error_max_m", note="100 x the reference's measured floor"),
    "order": _Bound("convergence order of the pose error from dt to dt/2", "", "convergence_order", True),
}


def _bound(key: str) -> tuple[_Bound, str]:
    """The bound a budget key sets and its operator: ``≥`` for a key ending in ``_min``, else ``≤``."""
    name, op = (key[:-len(MIN_SUFFIX)], "≥") if key.endswith(MIN_SUFFIX) else (key, "≤")
    if name in VALIDATE_BOUNDS:
        return VALIDATE_BOUNDS[name], op
    m = METRICS.get(name)
    if m is None:
        return _Bound(metric_label(name), "", name), op
    label = m.label[:-len(f" ({m.unit})")] if m.label.endswith(f" ({m.unit})") else m.label
    # a unit that is a ratio ("/ S_E") is already in the label
    return _Bound(label, m.unit if label != m.label else "", name, m.order_one), op


def _value(b: _Bound, v) -> str:
    text = _g3(v) if b.order_one and _finite(v) is not None else _sci(v, 1)
    return f"{text} {b.unit}" if b.unit and text != "—" else text


def _budget_parts(budget, metrics: dict | None = None) -> list[str]:
    """Each bound of a budget in words, ``label ≤ value unit``; with ``metrics``, the measured value after it."""
    if not isinstance(budget, dict) or not budget:
        return []
    parts = []
    for k, v in budget.items():
        b, op = _bound(str(k))
        notes = [b.note] if b.note else []
        if metrics is not None:
            got = metrics.get(b.metric)
            notes.append("not measured" if _finite(got) is None else f"measured {_value(b, got)}")
        parts.append(f"{b.label} {op} {_value(b, v)}" + (f" ({'; '.join(notes)})" if notes else ""))
    return parts


def _either(budget) -> bool:
    """Validate's budget: within when either bound holds (harness/validate.py), not every one."""
    return isinstance(budget, dict) and len(budget) > 1 and \
        all(_bound(str(k))[0] in VALIDATE_BOUNDS.values() for k in budget)


def _budget_text(budget, metrics: dict | None = None) -> str:
    """A budget in words: its bounds joined by "; " (all must hold), or by " or " for validate's
    (:data:`VALIDATE_BOUNDS`); "" for none."""
    return (" or " if _either(budget) else "; ").join(_budget_parts(budget, metrics))


def _budget_badge(run: dict) -> str:
    """within budget / outside budget / not assessed, with the bounds, measured values and source as tooltip."""
    wb, budget, status = run.get("within_budget"), run.get("budget"), str(run.get("status"))
    bounds = _budget_text(budget, run.get("metrics") or {})
    rule = "either bound holds" if _either(budget) else "every bound holds"
    if wb is True:
        text, kind, why = "within budget", "good", f"Within budget ({rule}): {bounds}."
    elif wb is False:
        text, kind, why = "outside budget", "bad", f"Outside budget (within when {rule}): {bounds}."
    else:
        text, kind = "not assessed", "neutral"
        if str(run.get("engine", "")).startswith("reference"):
            why = "A reference: the truth the engines are measured against, so it is not judged."
        elif status != "ok":
            why = f"Not assessed: the run is {status}."
        elif not bounds:
            why = ("Not assessed: no tolerance is committed for this scenario, engine and integrator "
                   "(harness/budgets.json); the run is reported, not judged.")
        else:
            why = f"Not assessed: a bounded metric is missing. Bounds: {bounds}."
    src = run.get("budget_source")
    src = (src.get("source") or src.get("rule")) if isinstance(src, dict) else None
    if src:
        why += f" Budget source: {src}."
    if run.get("budget_note"):
        why += f" Note: {run['budget_note']}"
    return _badge(text, kind, why)


def _budget_lines(run: dict) -> str:
    """The bounds under the badge, one a line (validate's joined by "or")."""
    budget = run.get("budget")
    parts = [_e(p) for p in _budget_parts(budget)]
    if not parts:
        return ("the reference" if str(run.get("engine", "")).startswith("reference")
                else "no committed tolerance" if str(run.get("status")) == "ok" else "")
    return ("<br>or " if _either(budget) else "<br>").join(parts)


def _timing_note(summary: dict) -> str:
    """What the folder's timings hold, from its summary.json ``timing`` (older folders have none)."""
    timing = summary.get("timing") or {}
    parts = [f"{METRICS[k].label if k in METRICS else k}: {timing[k]}." for k in ("wall_time_s", "harness_time_s")
             if k in timing]
    return (" " + " ".join(_e(p) for p in parts)) if parts else ""


def _run_table(summary: dict, palette: _Palette) -> str:
    runs = sorted_runs(summary.get("runs", []))
    if not runs:
        return '<p class="missing">No runs recorded.</p>'
    valued = {k for k in METRICS if any(_finite((r.get("metrics") or {}).get(k)) is not None for r in runs)}
    # A column no run has a value of is left out (and named in the caption), unless no run has any value at
    # all: then the core columns stay so the table still says what was not measured.
    present = [m for m in METRICS.values() if m.key in valued or (not valued and m.core)]
    left_out = [m.label for m in METRICS.values() if m.core and m not in present]
    fixed = ['<th rowspan="2" class="runid">run</th>'] + \
        [f'<th rowspan="2">{h}</th>' for h in ("integrator", "dt<br><span class=unit>s</span>", "status", "budget")]
    groups: list[list] = []
    for g in (m.group for m in present):
        if groups and groups[-1][0] == g:
            groups[-1][1] += 1
        else:
            groups.append([g, 1])
    head1 = "".join(fixed) + \
        "".join(f'<th colspan="{n}" class="group">{_e(g)}</th>' for g, n in groups)
    head2 = "".join(f"<th>{_e(m.header)}<br><span class=unit>{_e(m.unit)}</span></th>" for m in present)
    ncol = len(fixed) + len(present)
    rows = []
    # An ok run's reason is a note (e.g. its contact model): each distinct note once, under the table
    notes = list(dict.fromkeys(str(r["reason"]) for r in runs if r.get("reason") and str(r.get("status")) == "ok"))
    for r in runs:
        m = r.get("metrics") or {}
        eng = str(r.get("engine"))
        swatch = f'<span class="swatch" style="background:{palette(eng)}" title="{_e(eng)}"></span>'
        status = str(r.get("status"))
        ref = (f'<sup class="noteref"><a href="#run-note-{notes.index(str(r["reason"])) + 1}">'
               f'{notes.index(str(r["reason"])) + 1}</a></sup>' if status == "ok" and r.get("reason") else "")
        cells = [f'<td class="runid">{swatch}{_e(r.get("id"))}{ref}</td>',
                 f"<td>{_e(r.get('integrator') or '—')}</td>", f"<td class=num>{_sci(r.get('dt'), 1)}</td>",
                 f"<td>{_status_badge(r.get('status'))}</td>",
                 f'<td>{_budget_badge(r)}<div class="small budget">{_budget_lines(r)}</div></td>']
        for k in (p.key for p in present):
            v = _g3(m.get(k)) if _order_one(k) else _sci(m.get(k), 1)
            cells.append(f"<td class=num>{v}</td>")
        rows.append(f'<tr class="run status-{_e(status)}" data-run="{_e(r.get("id"))}" data-status="{_e(status)}">'
                    + "".join(cells) + "</tr>")
        if status != "ok":
            reason = r.get("reason") or "(no reason recorded)"
            rows.append(f'<tr class="reason status-{_e(status)}" data-reason-for="{_e(r.get("id"))}">'
                        f'<td colspan="{ncol}"><div class="reasontext"><b>{_e(status)}</b> — {_e(reason)}</div>'
                        "</td></tr>")
    noted = "".join(
        f'<li id="run-note-{k}"><span class="runid">'
        f'{_e(", ".join(str(r.get("id")) for r in runs if str(r.get("status")) == "ok" and r.get("reason") == n))}'
        f"</span>: {_e(n)}</li>" for k, n in enumerate(notes, start=1))
    return ('<div class="tablewrap"><table class="runs" id="run-table"><thead>'
            f"<tr>{head1}</tr><tr>{head2}</tr></thead><tbody>" + "".join(rows) + "</tbody></table></div>"
            + (f'<ol class="runnotes" id="run-notes">{noted}</ol>' if notes else "")
            + '<p class="caption">Metrics as defined in docs/design.md: drifts are maxima over samples relative to the '
              'scales S_E, S_P, S_L above; errors vs the reference are maxima over bodies and samples; '
              '— means the metric does not apply to the run or was not measured. Hover a budget badge for the '
              'measured values and where the budget comes from.' + _timing_note(summary)
            + (f" No run has a value of: {_e(', '.join(left_out))}, so those columns are left out." if left_out else "")
            + "</p>")


# redham validate's verdict per engine (summary["verdicts"], harness/validate.py) -> badge text, kind
VERDICT_BADGES = {"pass": ("validation passed", "good"), "fail": ("validation failed", "bad"),
                  "unsupported": ("unsupported", "neutral"), "vacuous": ("vacuous: nothing moved", "bad"),
                  "inconclusive": ("inconclusive: not resolved", "bad")}


def _missing_runs(summary: dict) -> list[str]:
    """The planned runs a folder has no result of; [] for a whole folder (``complete`` not false)."""
    if summary.get("complete", True) is not False:
        return []
    missing = summary.get("missing_runs")
    return [str(m) for m in missing] if isinstance(missing, list) and missing else ["(not recorded which)"]


def _verdict(summary: dict) -> str:
    runs = [r for r in summary.get("runs", []) if isinstance(r, dict)]
    count = lambda key, val: sum(1 for r in runs if r.get(key) == val)  # noqa: E731
    parts = [f"{len(runs)} run(s)", f"{count('status', 'ok')} ok", f"{count('status', 'unsupported')} unsupported",
             f"{count('status', 'failed')} failed"]
    assessed = count("within_budget", True) + count("within_budget", False)
    if assessed:
        parts += [f"{count('within_budget', True)} within budget", f"{count('within_budget', False)} outside budget",
                  f"{len(runs) - assessed} not assessed"]
    else:
        parts.append("no run assessed against a budget")
    bad = count("status", "failed") + count("within_budget", False)
    missing = _missing_runs(summary)
    kind = "bad" if bad or missing else "good"
    out = f'<p class="verdict {kind}">' + " · ".join(parts) + "</p>"
    if missing:     # an interrupted or crashed run: never shown as if it were whole
        out += (f'<p class="verdict bad incomplete">INCOMPLETE: {len(missing)} planned run(s) have no result '
                f'(the run was interrupted or crashed): {_e(", ".join(missing))}</p>')
    verdicts = summary.get("verdicts")
    if isinstance(verdicts, dict) and verdicts:
        rows = []
        for engine, v in sorted(verdicts.items(), key=lambda kv: engine_order_key(kv[0])):
            word = str(v.get("verdict", "?"))
            text, cls = VERDICT_BADGES.get(word, (word, "neutral"))
            rows.append(f"<li>{_badge(text, cls, f'redham validate: {text}')} <b>{_e(engine)}</b>: "
                        f"{_e(v.get('line', ''))}</li>")
        out += '<ul class="verdicts">' + "".join(rows) + "</ul>"
    return out + _import_notes(summary)


def _conformance_table(summary: dict) -> str:
    """summary["conformance"] (harness/conformance.py): one row per engine and check, value against bound;
    "" for a folder without it."""
    conf = summary.get("conformance")
    if not isinstance(conf, list) or not conf:
        return ""
    rows = []
    for c in conf:
        checks = c.get("checks") or {}
        if not checks:
            rows.append(f"<tr><td>{_e(c.get('engine', '?'))}</td><td>{_status_badge(c.get('status'))}</td>"
                        f"<td></td><td></td><td></td><td>{_e(c.get('reason') or '')}</td></tr>")
        for name, k in checks.items():
            ok = k.get("passed")
            rows.append(f"<tr><td>{_e(c.get('engine', '?'))}</td><td>{_e(name)}</td><td>{_sci(k.get('value'))}</td>"
                        f"<td>{_sci(k.get('bound'))}</td><td>{_badge('pass' if ok else 'FAIL', 'good' if ok else 'bad')}"
                        f"</td><td>{_e(k.get('how', ''))}</td></tr>")
    return ('<h3 id="conformance">Dynamics conformance (integrator-free, at random states)</h3>'
            '<table class="conformance"><tr><th>engine</th><th>check</th><th>value</th><th>bound</th><th></th>'
            '<th>how</th></tr>' + "".join(rows) + "</table>")


def _import_notes(summary: dict) -> str:
    """What the robot file's import stripped (summary["import"], scenarios/robot_files.py), one per feature."""
    imported = summary.get("import")
    if not isinstance(imported, dict) or not imported.get("notes"):
        return ""
    items = "".join(f"<li>{_e(n)}</li>" for n in imported["notes"])
    return (f'<p class="import">Imported from {_e(imported.get("file", "?"))} ({_e(imported.get("format", "?"))}); '
            f'what the conservative reference does not have was removed for every run:</p>'
            f'<ul class="import-notes">{items}</ul>')


def _kv_table(d: dict, cls="kv") -> str:
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{_e(v if not isinstance(v, (dict, list)) else json.dumps(v))}</td></tr>"
                   for k, v in d.items())
    return f'<table class="{cls}">{rows}</table>'


def _joint_support(summary: dict, palette: _Palette) -> str:
    js = summary.get("joint_support")
    if not isinstance(js, dict) or not js:
        return '<p class="missing">Joint support: not measured (summary.json has no joint_support section).</p>'
    used = [j.get("type") for j in (summary.get("model") or {}).get("joints", []) if isinstance(j, dict)]
    types = sorted({t for v in js.values() if isinstance(v, dict) for t in v},
                   key=lambda t: (t not in used, t))
    head = "".join(f'<th>{_e(t)}{"<sup title=used by this scenario>*</sup>" if t in used else ""}</th>' for t in types)
    rows = []
    for eng, sup in sorted(js.items(), key=lambda kv: engine_order_key(kv[0])):
        sup = sup if isinstance(sup, dict) else {}
        cells = []
        for t in types:
            v = sup.get(t)
            if v is None:
                cells.append('<td class="js-missing">not measured</td>')
                continue
            v = str(v)
            kind = next((k for k in ("native", "composed", "unsupported") if v.startswith(k)), "other")
            if t in used or kind == "other":        # the scenario's joint types: the engine's note in full
                cells.append(f'<td class="js-{kind}">{_e(v)}</td>')
            else:                                   # the others: the word, the note on hover
                cells.append(f'<td class="js-{kind} js-short" title="{_e(v)}">{kind}</td>')
        rows.append(f'<tr><th><span class="swatch" style="background:{palette(str(eng))}"></span>{_e(eng)}</th>'
                    + "".join(cells) + "</tr>")
    note = ('<p class="caption">* joint type used by this scenario: each engine\'s note in full. For the other '
            "joint types hover a cell for the note.</p>" if any(t in used for t in types) else
            '<p class="caption">Hover a cell for the engine\'s note.</p>')
    return (f'<div class="tablewrap"><table class="matrix" id="joint-support"><thead><tr><th>engine</th>{head}</tr>'
            f'</thead><tbody>{"".join(rows)}</tbody></table></div>{note}')


def _versions(summary: dict) -> str:
    v = summary.get("versions")
    if isinstance(v, dict) and v:
        versions = dict(v)
    else:
        versions = {}
    if "redham" not in versions and summary.get("redham_version"):
        versions["redham"] = summary["redham_version"]
    derived = False
    for r in sorted_runs(summary.get("runs", [])):
        if r.get("engine") and r.get("engine") not in versions and r.get("engine_version"):
            versions[r["engine"]] = r["engine_version"]
            derived = True
    if not versions:
        return '<p class="missing">Versions: not recorded.</p>'
    note = ('<p class="caption">Engine versions not in the versions section are taken from the runs.</p>'
            if derived and isinstance(v, dict) and v else "")
    return _kv_table(versions) + note


def _machine(summary: dict) -> str:
    m = summary.get("machine")
    if not isinstance(m, dict) or not m:
        return '<p class="missing">Machine: not recorded.</p>'
    return _kv_table(m)


def _convergence_table(summary: dict) -> str:
    conv = summary.get("convergence")
    if not isinstance(conv, list) or not conv:
        return ""
    rows = []
    for c in sorted((c for c in conv if isinstance(c, dict)), key=study_order_key):
        p = _finite(c.get("fitted_order"))
        rows.append(f"<tr><td>{_e(c.get('engine'))}</td><td>{_e(c.get('integrator'))}</td>"
                    f"<td class=num>{', '.join(_sci(d, 1) for d in c.get('dts') or [])}</td>"
                    f"<td class=num>{'not measurable' if p is None else f'{p:.2f}'}</td>"
                    f"<td class=num>{_e(c.get('nominal_order', '—'))}</td><td>{_e(c.get('order_note') or '')}</td></tr>")
    return ('<div class="tablewrap"><table class="runs" id="convergence-table"><thead><tr><th>engine</th>'
            '<th>integrator</th><th>steps dt (s)</th><th>fitted order</th><th>nominal order</th><th>note</th>'
            '</tr></thead><tbody>' + "".join(rows) + "</tbody></table></div>")


def _header(summary: dict) -> str:
    """What was simulated: the scenario, the model, gravity, the initial state, the momentum and the scales.

    Gravity is ``summary["model"]["gravity"]`` (3 floats, m/s², world frame) and the initial state
    ``summary["initial_state"]`` (``q``, ``v``, optional ``seed`` and ``how``); each reads "not recorded" when absent.
    """
    model = summary.get("model") or {}
    mom = summary.get("momentum") or {}
    sc = summary.get("scales") or {}
    bits = []
    run = []
    if summary.get("description"):
        run.append(str(summary["description"]))
    if _finite(summary.get("duration")) is not None:
        run.append(f"{_g3(summary['duration'])} s simulated"
                   + (f", sampled every {_g3(summary['sample_dt'])} s" if _finite(summary.get("sample_dt")) else ""))
    if run:
        bits.append(f"<tr><th>scenario</th><td>{_e('; '.join(run))}</td></tr>")
    if model:
        joints = ", ".join(f"{j.get('name')} ({j.get('type')}, {j.get('dof')} dof)"
                           for j in model.get("joints", []) if isinstance(j, dict))
        bits.append(f"<tr><th>model</th><td>{_e(model.get('dof'))} dof; bodies "
                    f"{_e(', '.join(map(str, model.get('bodies', []))))}; joints {_e(joints)}</td></tr>")
    bits.append(f'<tr><th>gravity</th><td id="gravity">{_gravity(model.get("gravity"))}</td></tr>')
    base = summary.get("base") or {}
    if base.get("kind"):                               # redham validate: the base rule's outcome and its sources
        bits.append(f'<tr><th>base</th><td id="base">{_e(base["kind"])} ({_e(base.get("from"))}: '
                    f'{_e(base.get("how"))}); gravity from {_e(base.get("gravity_from"))}</td></tr>')
    bits.append(f'<tr><th>initial state</th><td>{_initial_state(summary.get("initial_state"), model)}</td></tr>')
    changes = (summary.get("import") or {}).get("changes")
    if isinstance(changes, list) and changes:        # redham validate's opt-ins (--repair-inertia, ...)
        bits.append('<tr><th>changes made on import</th><td id="import-changes"><ul>'
                    + "".join(f"<li>{_e(c)}</li>" for c in changes) + "</ul></td></tr>")
    floor = summary.get("reference_floor") or {}
    if _finite(floor.get("floor_m")) is not None:     # redham validate: the measured floor and the motion
        bits.append(f'<tr><th>reference floor</th><td id="reference-floor">{_sci(floor["floor_m"])} m '
                    f"({_e(floor.get('how', ''))}); the reference moved {_sci(floor.get('motion_m'))} m "
                    f"({_e(floor.get('motion_how', ''))})</td></tr>")
    if mom.get("mu") is not None:
        mu = ", ".join(_sci(x, 3) for x in mom["mu"])
        iso = mom.get("isotropy_dim")
        bits.append(f"<tr><th>momentum μ (linear, angular)</th><td>[{mu}]"
                    f"{'' if iso is None else f'; isotropy dimension {_e(iso)}'}</td></tr>")
    if sc:
        bits.append("<tr><th>scales</th><td>"
                    f"S_E = {_sci(sc.get('energy'), 3)} J; S_P = {_sci(sc.get('linear_momentum'), 3)} kg·m/s; "
                    f"S_L = {_sci(sc.get('angular_momentum'), 3)} kg·m²/s</td></tr>")
    return '<table class="kv" id="header">' + "".join(bits) + "</table>"


NOT_RECORDED = '<span class="missing">not recorded in summary.json</span>'


def _vector(xs, digits: int = 4) -> str:
    return "(" + ", ".join(_gn(x, digits) for x in xs) + ")"


def _gravity(g) -> str:
    """``model.gravity``: the vector in m/s², world frame, and its magnitude (or "none" when zero)."""
    if not isinstance(g, (list, tuple)) or len(g) != 3 or any(_finite(x) is None for x in g):
        return NOT_RECORDED if g is None else _e(g)
    norm = float(sum(float(x) ** 2 for x in g) ** 0.5)
    if norm == 0:
        return "none: g = (0, 0, 0) m/s²"
    return f"g = {_vector(g)} m/s² in the world frame (|g| = {_gn(norm, 4)} m/s²)"


def _initial_state(state, model: dict) -> str:
    """``initial_state``: q and v per joint when their lengths match the joints' dofs, else as two lists."""
    if not isinstance(state, dict) or not (state.get("q") or state.get("v")):
        return NOT_RECORDED
    q, v = list(state.get("q") or []), list(state.get("v") or [])
    joints = [j for j in model.get("joints", []) if isinstance(j, dict)]
    dofs = [int(_finite(j.get("dof")) or 0) for j in joints]
    rows = []
    if joints and len(q) == len(v) == sum(dofs):
        k = 0
        for j, n in zip(joints, dofs):
            rows.append((f"{j.get('name')} ({j.get('type')})", q[k:k + n], v[k:k + n]))
            k += n
    else:
        rows.append(("all joints", q, v))
    how = [str(state["how"])] if state.get("how") else []
    if state.get("seed") is not None:
        how.append(f"seed {state['seed']}")
    if _finite(state.get("kinetic_energy_J")) is not None:
        how.append(f"kinetic energy {_sci(state['kinetic_energy_J'])} J")
    if state.get("slowest_body") is not None and _finite(state.get("slowest_body_twist_norm")) is not None:
        how.append(f"slowest body {state['slowest_body']} (COM twist norm {_g3(state['slowest_body_twist_norm'])})")
    return ('<table class="state" id="initial-state"><thead><tr><th>joint</th><th>q (joint coordinates)</th>'
            '<th>v (joint velocities)</th></tr></thead><tbody>'
            + "".join(f"<tr><td>{_e(name)}</td><td>{_vector(qs)}</td><td>{_vector(vs)}</td></tr>"
                      for name, qs, vs in rows) + "</tbody></table>"
            + (f'<div class="small">{_e("; ".join(how))}</div>' if how else ""))


def _control_section(summary: dict) -> str:
    """Controlled scenarios: how the loop is closed (continuous vs zero-order hold), gains, roots, rate, fit window."""
    c = _control_info(summary)
    if not c:
        return ""
    dt_c = _finite(c.get("control_dt"))
    period = f"{dt_c:.3g} s" if dt_c is not None else "(control period not recorded)"
    dts = sorted({d for d in (_finite(r.get("dt")) for r in summary.get("runs", []) if isinstance(r, dict))
                  if d and d > 0})
    per = ("; " + ", ".join(f"{round(dt_c / d)} engine step{'s' if round(dt_c / d) != 1 else ''} of {d:.3g} s"
                            for d in dts) + " per period") if dts and dt_c else ""
    own = sorted({v for v in (_finite((r.get("metrics") or {}).get("control_dt_s"))
                              for r in summary.get("runs", []) if isinstance(r, dict)) if v is not None}
                 - ({dt_c} if dt_c is not None else set()))
    if own:      # a run held its input over another period than the summary's (not written by redham run today)
        per += "; some runs record another control period: " + ", ".join(f"{v:.3g} s" for v in own)
    zoh = ("<p class=\"zoh\" id=\"control-zoh\"><b>How the loop is closed.</b> The references "
           "(reference-reduced, reference-full) evaluate the control continuously inside the right-hand side of "
           "the equations of motion. The engines read their state once per control period "
           f"<code>control_dt</code> = {_e(period)}, compute the control there and hold it constant over the "
           f"period (zero-order hold){_e(per)}. A gap between an engine's tracking and the references' therefore "
           "includes the effect of the hold as well as the engine's own integration error: held inputs leave an "
           "error floor, so an engine's error falls at the designed rate until it meets the floor, and the rate fitted "
           "over the window comes out lower. Halving the control period halves the engines' departure from the "
           "references (first order, checked by the crosscheck tests; docs/tracking.md).</p>")
    kp, kd, roots = c.get("K_P") or [], c.get("K_D") or [], c.get("roots") or []
    n = max(len(kp), len(kd), len(roots))
    rows = []
    for k in range(n):
        rk = roots[k] if k < len(roots) else None
        rtxt = ", ".join(_g3(x) for x in rk) if isinstance(rk, (list, tuple)) else _g3(rk)
        rows.append(f"<tr><td class=num>{k}</td><td class=num>{_g3(kp[k] if k < len(kp) else None)}</td>"
                    f"<td class=num>{_g3(kd[k] if k < len(kd) else None)}</td><td class=num>{rtxt}</td></tr>")
    gains = ('<div class="tablewrap"><table class="runs" id="control-gains"><thead><tr><th>output channel</th>'
             "<th>K_P<br><span class=unit>1/s²</span></th><th>K_D<br><span class=unit>1/s</span></th>"
             "<th>designed roots<br><span class=unit>1/s</span></th></tr></thead><tbody>"
             + "".join(rows) + "</tbody></table></div>") if n else ""
    rate = _designed_rate(summary)
    t0, t1 = _fit_window(summary)
    window = "not recorded" if t0 is None else f"[{t0:.3g} s, {'end of the run' if t1 is None else f'{t1:.3g} s'}]"
    kv = [("output", c.get("output")), ("inputs", c.get("inputs")),
          ("control period control_dt", period),
          ("designed decay rate", "not recorded" if rate is None else
           f"{rate:.3g} 1/s (slowest real part of the designed roots)"),
          ("rate-fit window", window + ": the fitted rate is minus the least-squares slope of log(tracking error) "
                                       "over it"),
          ("report length L", None if c.get("report_length_m") is None else
           f"{_g3(c.get('report_length_m'))} m (a radian of orientation error counts as L metres)")]
    kvt = ('<table class="kv" id="control-info">' + "".join(
        f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in kv if v is not None) + "</table>")
    known = {"output", "inputs", "control_dt", "designed_rate", "fit_window_s", "report_length_m", "K_P", "K_D", "roots"}
    rest = {k: v for k, v in c.items() if k not in known}
    return (zoh + kvt + gains + ('<p class="caption">Each output channel k is a second-order error system '
                                 's² + K_D s + K_P with the roots listed.</p>' if n else "")
            + (_kv_table(rest) if rest else ""))
