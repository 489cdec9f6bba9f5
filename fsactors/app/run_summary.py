"""What ``fsactors start`` prints when a run ends: a short table of the report (mission, final
state, laps with their times and penalties, cones, off course, E-stop, real-time factor, the
score) and where the run's files are; or the same as JSON (``--json``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich import box
from rich.console import RenderableType
from rich.table import Table
from rich.text import Text

# the run folder's files a user opens, in the order they are listed
RUN_FILES = ("report.json", "score.md", "report.png", "track.png", "run.mcap", "trace.json")
JSON_KEYS = ("mission", "completed", "final_as_state", "laps", "cones_hit", "off_course",
             "ebs_triggered", "ebs_reaction_ms", "sim_time_s", "wall_time_s", "realtime_factor",
             "interrupted")


def run_files(out: Path) -> dict[str, Path]:
    """The run folder (``folder``) and those of its files that exist, by name."""
    files = {"folder": out}
    files.update({name: out / name for name in RUN_FILES if (out / name).is_file()})
    return files


def summary_json(report: dict[str, Any], files: dict[str, Path]) -> dict[str, Any]:
    """The machine-readable summary: the report's headline keys, its score and the files."""
    return {**{k: report.get(k) for k in JSON_KEYS}, "score": report.get("score"),
            "files": {k: str(p) for k, p in files.items()}}


def _s(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def summary(report: dict[str, Any], files: dict[str, Path]) -> list[RenderableType]:
    """Renderables for a rich console: the headline, the laps and the outcome (the files:
    :func:`file_lines`)."""
    ok = report["completed"]
    state = f"AS {report['final_as_state']}"
    if report["final_as_state"] != report["expected_final_as_state"]:
        state += f", expected {report['expected_final_as_state']}"
    head = Text.assemble(
        (f"{report['mission']}: ", "bold"),
        ("completed" if ok else "not completed", "bold green" if ok else "bold red"),
        f" ({state})\nsim {_s(report['sim_time_s'], 1)} s, wall {_s(report['wall_time_s'], 1)} s, "
        f"real-time factor {_s(report['realtime_factor'], 2)}")
    out: list[RenderableType] = [head]
    score = report.get("score")
    laps = score["laps"] if score else report["laps"]
    if laps:
        table = Table(box=box.SIMPLE_HEAD, pad_edge=False)
        for col in ("lap", "time (s)", "timed", "cones", "off course", "penalty (s)"):
            table.add_column(col, justify="left" if col == "timed" else "right")
        for lap in laps:
            table.add_row(str(lap["index"]), _s(lap["time_s"]), "yes" if lap["timed"] else "no",
                          str(lap.get("cones", "-")), str(lap.get("off_course", "-")),
                          _s(lap.get("penalty_s"), 1))
        out.append(table)
    ebs = "no"
    if report["ebs_triggered"]:
        ebs = "yes" + (f", {report['ebs_reaction_ms']:.0f} ms after the fault"
                       if report["ebs_reaction_ms"] is not None else "")
        if report["emergency_reason"]:
            ebs += f" ({report['emergency_reason']})"
    if report["cones_hit"] is None:  # no referee ran (the car, or hardware in the loop)
        lines = [f"cones hit -, off course - (no referee), E-stop {ebs}"]
    else:
        lines = [f"cones hit {report['cones_hit']}, off course {report['off_course']}, "
                 f"E-stop {ebs}"]
    if report["dnf"]:
        lines.append(f"DNF: {report['dnf_reason']}")
    if report.get("interrupted"):
        lines.append(f"interrupted by {report['interrupted']['signal']}")
    if score:
        lines.append(f"score: {score['points']:.2f} of {score['points_max']:.0f} points "
                     f"({score['rules']})")
        if score["dq"]:
            lines.append(f"  DQ: {score['dq_reason']}")
        else:
            lines.append(f"  corrected time {_s(score['corrected_time_s'])} s"
                         + (" (mean of the timed laps + penalties)"
                            if score["mission"] == "skidpad" else "")
                         + f"; Tmin {_s(score['t_min_s'])} s")
            lines.append(f"  Tmin from {score['t_min_from']}")
    out.append(Text("\n".join(lines)))
    return out


def file_lines(files: dict[str, Path]) -> list[str]:
    """``name  path`` a line (printed unwrapped, so that a path can be copied whole)."""
    width = max(map(len, files))
    return [f"{name:<{width}}  {path}" for name, path in files.items()]
