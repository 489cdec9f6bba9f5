"""A campaign's results: ``results.json`` (the rows as they are, with totals), ``results.csv``
(one row per run, nested figures as dotted columns, lists as JSON) and ``summary.html`` (lap
time by track and parameters per mission, failures highlighted, a link to each run's plot)."""

from __future__ import annotations

import csv
import html
import io
import json
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

FIRST = ("run_id", "mission", "track", "seed", "perception", "params", "faults", "sets", "runtime",
         "status", "reason", "passed", "verdict", "completed", "lap_mean_s", "laps", "cones_hit", "off_course",
         "ebs_triggered", "ebs_reaction_ms", "sim_time_s", "wall_s", "disk_bytes")


def lap_mean_s(row: dict[str, Any]) -> float | None:
    """Mean of the run's timed laps (s), None without one."""
    timed = [lap["time_s"] for lap in row.get("laps") or () if lap.get("timed", True)]
    return round(sum(timed) / len(timed), 3) if timed else None


def flatten(row: dict[str, Any]) -> dict[str, Any]:
    """One CSV row: nested mappings as ``a.b`` columns, lists (and ``params``) as JSON."""
    out: dict[str, Any] = {}

    def put(prefix: str, v: Any) -> None:
        if isinstance(v, dict) and prefix not in ("params",):
            for k, x in v.items():
                put(f"{prefix}.{k}" if prefix else str(k), x)
        elif isinstance(v, (list, tuple, dict)):
            out[prefix] = json.dumps(v, default=str)
        else:
            out[prefix] = "" if v is None else v

    put("", {**row, "lap_mean_s": lap_mean_s(row)})
    return out


def totals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r["status"] == "ok"]
    return {"runs": len(rows), "ok": len(ok), "failed": len(rows) - len(ok),
            "passed": sum(bool(r.get("passed")) for r in rows),
            "completed": sum(bool(r.get("completed")) for r in rows),
            "cones_hit_total": sum(r.get("cones_hit") or 0 for r in rows),
            "wall_s_total": round(sum(r.get("wall_s") or 0 for r in rows), 1),
            "sim_s_total": round(sum(r.get("sim_time_s") or 0 for r in rows), 1),
            "disk_bytes_total": sum(r.get("disk_bytes") or 0 for r in rows)}


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_results(out: Path, rows: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    """``results.json``, ``results.csv`` and ``summary.html`` in ``out`` for ``rows``."""
    _atomic(out / "results.json", json.dumps(
        {**meta, "totals": totals(rows), "runs": rows}, indent=1, default=str))
    flat = [flatten(r) for r in rows]
    cols = [c for c in FIRST if any(c in f for f in flat)]
    cols += sorted({c for f in flat for c in f} - set(cols))
    buf = io.StringIO()
    w = csv.DictWriter(buf, cols, restval="")
    w.writeheader()
    w.writerows(flat)
    _atomic(out / "results.csv", buf.getvalue())
    _atomic(out / "summary.html", summary_html(rows, meta, out))


def read_csv(path: Path) -> list[dict[str, Any]]:
    """A results.csv back as rows of typed values (numbers, booleans, JSON lists) for the
    columns a comparison reads."""
    with Path(path).open(newline="") as f:
        return [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(f)]


def _value(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    if text[0] in "[{":
        try:
            return json.loads(text)
        except ValueError:
            return text
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _params_label(row: dict[str, Any]) -> str:
    parts = [f"{k}={v}" for k, v in sorted((row.get("params") or {}).items())]
    parts += list(row.get("faults") or [])
    return ", ".join(parts) or "(defaults)"


CSS = """body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;margin:.5em 0 1.5em}
td,th{border:1px solid #bbb;padding:3px 7px;text-align:right}th{background:#eee}
td.l,th.l{text-align:left}.fail{background:#f6c5c5}.ok{background:#d9f2d9}a{color:#036}"""


def summary_html(rows: list[dict[str, Any]], meta: dict[str, Any], out: Path) -> str:
    """Per mission, lap time (mean timed lap, s) by track (rows) and parameter set (columns),
    one value per seed, red where a run failed; then every failed run with its reason."""
    e = html.escape
    t = totals(rows)
    parts = [f"<!doctype html><meta charset=utf-8><title>{e(meta.get('name', 'campaign'))}</title>"
             f"<style>{CSS}</style><h1>Campaign {e(str(meta.get('name', '')))}</h1>",
             f"<p>{t['runs']} runs: {t['ok']} ok, <b>{t['failed']} failed</b> (red); "
             f"{t['passed']} passed (completed, or the EBS on a fault), the others yellow; "
             f"cones hit {t['cones_hit_total']}; "
             f"{t['sim_s_total']} s simulated in {t['wall_s_total']} s of run wall time.</p>"]
    by_mission: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_mission[r["mission"]].append(r)
    for mission, mrows in by_mission.items():
        sets = sorted({_params_label(r) for r in mrows})
        tracks = sorted({r["track"] for r in mrows})
        cells: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
        for r in mrows:
            cells[(r["track"], _params_label(r))].append(r)
        parts.append(f"<h2>{e(mission)}: lap time (s) by track and parameters, per seed</h2><table>"
                     "<tr><th class=l>track</th>" + "".join(f"<th>{e(s)}</th>" for s in sets) + "</tr>")
        for tr in tracks:
            parts.append(f"<tr><td class=l>{e(tr)}</td>")
            for s in sets:
                runs = sorted(cells.get((tr, s), []), key=lambda r: r["seed"])
                vals = " ".join(_cell(r, out) for r in runs)
                parts.append(f"<td class={_mark(runs)}>{vals}</td>" if runs else "<td></td>")
            parts.append("</tr>")
        parts.append("</table>")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        parts.append("<h2>Failed runs</h2><table><tr><th class=l>run</th><th class=l>reason</th>"
                     "<th>wall s</th><th class=l>files</th></tr>")
        for r in failed:
            parts.append(f"<tr class=fail><td class=l>{e(r['run_id'])}</td><td class=l>{e(r['reason'])}</td>"
                         f"<td>{r.get('wall_s', '')}</td><td class=l>{_links(r, out)}</td></tr>")
        parts.append("</table>")
    return "\n".join(parts) + "\n"


def _mark(runs: list[dict[str, Any]]) -> str:
    if any(r["status"] != "ok" for r in runs):
        return "fail"
    return "ok" if all(r.get("passed") for r in runs) else "warn"


def _cell(r: dict[str, Any], out: Path) -> str:
    lap = lap_mean_s(r)
    text = f"s{r['seed']}: " + (f"{lap:.2f}" if lap is not None else "-")
    if r.get("cones_hit"):
        text += f" ({r['cones_hit']} cones)"
    png = Path("runs") / r.get("folder", "") / "report.png"
    title = html.escape(r["reason"] or r.get("verdict") or r["run_id"], quote=True)
    if (out / png).is_file():
        return f'<a href="{html.escape(png.as_posix(), quote=True)}" title="{title}">{html.escape(text)}</a>'
    return f'<span title="{title}">{html.escape(text)}</span>'


def _links(r: dict[str, Any], out: Path) -> str:
    folder = Path("runs") / r.get("folder", "")
    return " ".join(f'<a href="{html.escape((folder / n).as_posix(), quote=True)}">{n}</a>'
                    for n in ("report.png", "report.json", "run.mcap") if (out / folder / n).is_file())
