"""FS points of one simulated run, from the referee's laps and penalties.

Rules: Formula Student Rules 2026 v1.1, Driverless Cup (the same figures in the 2027 v1.0 text):

* Penalties (D 10.1.7): a cone down or out (DOO) is +2 s (skidpad +0.2 s); off course (OC) is
  +10 s in autocross and trackdrive and a disqualification (DQ) in acceleration and skidpad; an
  unsafe stop (USS: not stopped in the stop zone, or AS Finished not reached) is a DQ, in
  trackdrive -50 points. Every DOO of the run counts, entry and exit cones included (D 10.1.4).
* Run time: skidpad the mean of the timed right and left laps, penalties added after the mean
  (D 4.2.2); acceleration the one lap; autocross the lap; trackdrive the sum of the 10 laps.
* Points (D 9.3): skidpad and acceleration by D 9.1.1,
  ``(Pmax - Pmin) ((Tmax - Tteam) / (Tmax - Tmin))^2 + Pmin`` with ``Pmin = 0.05 Pmax`` and
  ``Tmax`` 1.7 (skidpad) or 2.25 (acceleration) times ``Tmin``; autocross (D 9.3.2)
  ``0.9 Pmax (Tmax - Tteam) / (Tmax - Tmin) + 0.1 Pmax`` with ``Tmax`` the lap at 6 m/s;
  trackdrive (D 9.3.3-4) ``0.75 Pmax (Tmax / Tteam - 1)`` with ``Tmax = 2 Tmin``, plus 2.5 % of
  ``Pmax`` per completed lap (also after a DNF). ``Tteam`` is capped at ``Tmax``; points stay in
  ``0..Pmax`` (A 1.2.8); a DNF scores as a DQ (D 1.1.5).
* ``Tmin`` is the fastest corrected time of all teams: a run alone has no other team's, so it is
  the run's own time unless a best time is given (``best_time_s``), then the faster of the two.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

RULES = "FS Rules 2026 v1.1, Driverless Cup"
PENALTY_CONE_S = {"skidpad": 0.2}
PENALTY_CONE_DEFAULT_S = 2.0
PENALTY_OFF_COURSE_S = 10.0
OFF_COURSE_IS_DQ = frozenset({"skidpad", "acceleration"})
USS_POINTS = {"trackdrive": -50.0}  # elsewhere an unsafe stop is a DQ
AUTOCROSS_TMAX_SPEED = 6.0  # m/s: autocross Tmax is the lap driven at this speed


@dataclass(frozen=True)
class Formula:
    """One mission's points: ``Pmax`` and the rule that maps corrected time to points."""

    points_max: float
    kind: str  # "default" (D 9.1.1), "autocross" (D 9.3.2), "trackdrive" (D 9.3.3)
    tmax_factor: float = 0.0  # Tmax / Tmin ("default", "trackdrive")
    points_min_share: float = 0.0  # Pmin / Pmax


FORMULAS = {
    "skidpad": Formula(75.0, "default", 1.7, 0.05),
    "acceleration": Formula(75.0, "default", 2.25, 0.05),
    "autocross": Formula(100.0, "autocross", 0.0, 0.1),
    "trackdrive": Formula(200.0, "trackdrive", 2.0),
}
TRACKDRIVE_LAP_SHARE = 0.025  # of Pmax per completed lap


def cone_penalty_s(mission: str) -> float:
    """Seconds added per cone down or out in ``mission``."""
    return PENALTY_CONE_S.get(mission, PENALTY_CONE_DEFAULT_S)


def time_penalties_s(mission: str, cones: int, off_course: int) -> float:
    """Seconds added for ``cones`` DOO and ``off_course`` excursions (an excursion that is a DQ
    in ``mission`` adds none)."""
    oc = 0.0 if mission in OFF_COURSE_IS_DQ else PENALTY_OFF_COURSE_S
    return cones * cone_penalty_s(mission) + off_course * oc


def run_time_s(mission: str, laps: Sequence[tuple[float, bool]]) -> float:
    """The run time before penalties (s) from ``(time_s, timed)`` laps: the mean of the timed
    laps in skidpad, else their sum (0 without a timed lap)."""
    timed = [t for t, is_timed in laps if is_timed]
    if mission == "skidpad":
        return sum(timed) / len(timed) if timed else 0.0
    return sum(timed)


def lap_of(t: float, lap_ends: Sequence[float]) -> int | None:
    """Index of the lap a penalty at run time ``t`` (s) belongs to: the first lap ending at or
    after it; after the last lap, the last one (exit cones count for the run); None without a
    lap."""
    for i, end in enumerate(lap_ends):
        if t <= end:
            return i
    return len(lap_ends) - 1 if lap_ends else None


def score_run(
    mission: str,
    laps: Sequence[tuple[float, bool]],
    lap_ends: Sequence[float],
    penalties: Sequence[tuple[str, float, float, float]],
    *,
    laps_required: int,
    dnf_reason: str = "",
    stopped_ok: bool = True,
    lap_length_m: float | None = None,
    best_time_s: float | None = None,
) -> dict | None:
    """The run's score as plain data, or None for a mission without points.

    ``laps``: ``(time_s, timed)`` per lap; ``lap_ends``: the run time (s) each lap ended (kept
    as each lap's ``end_s``);
    ``penalties``: ``(kind, t, x, y)``, kind ``cone`` or ``off_course``; ``stopped_ok``: stopped
    in the stop zone and in AS Finished (else an unsafe stop); ``lap_length_m``: the autocross
    lap (its Tmax); ``best_time_s``: another team's best corrected time (s), if known."""
    formula = FORMULAS.get(mission)
    if formula is None:
        return None
    if best_time_s is not None and not best_time_s > 0:
        raise ValueError(f"best time must be > 0 s, not {best_time_s}")
    per_cone = cone_penalty_s(mission)
    oc_s = None if mission in OFF_COURSE_IS_DQ else PENALTY_OFF_COURSE_S
    rows = [{"index": i + 1, "time_s": round(t, 3), "timed": timed,
             "end_s": round(lap_ends[i], 3) if i < len(lap_ends) else None, "cones": 0,
             "off_course": 0, "penalty_s": 0.0} for i, (t, timed) in enumerate(laps)]
    cones = sum(1 for k, *_ in penalties if k == "cone")
    off = sum(1 for k, *_ in penalties if k == "off_course")
    for kind, t, _, _ in penalties:
        i = lap_of(t, lap_ends[:len(rows)])
        if i is None:
            continue
        key = "cones" if kind == "cone" else "off_course"
        rows[i][key] += 1
    for r in rows:
        r["penalty_s"] = round(time_penalties_s(mission, r["cones"], r["off_course"]), 3)

    dq = []
    if dnf_reason:
        dq.append(f"DNF: {dnf_reason}")
    elif len(laps) < laps_required:
        dq.append(f"DNF: {len(laps)} of {laps_required} laps")
    if off and oc_s is None:
        dq.append(f"off course in {mission} ({off}x)")
    unsafe = not dnf_reason and len(laps) >= laps_required and not stopped_ok
    if unsafe and mission not in USS_POINTS:
        dq.append("unsafe stop (not stopped in the zone in AS Finished)")

    raw = run_time_s(mission, laps) if not dq else None
    pen = time_penalties_s(mission, cones, off)
    corrected = raw + pen if raw is not None else None
    t_min = t_max = None
    points = 0.0
    if corrected is not None:
        t_min = corrected if best_time_s is None else min(best_time_s, corrected)
        points, t_max = _points(formula, corrected, t_min, lap_length_m)
    if formula.kind == "trackdrive":
        points += TRACKDRIVE_LAP_SHARE * formula.points_max * min(len(laps), laps_required)
        if unsafe:
            points += USS_POINTS[mission]
    points = min(max(points, 0.0), formula.points_max)
    return {
        "rules": RULES,
        "mission": mission,
        "laps": rows,
        "cones": cones,
        "off_course": off,
        "penalty_per_cone_s": per_cone,
        "penalty_per_off_course_s": oc_s,  # None: an excursion is a DQ
        "run_time_s": _r(raw),
        "penalties_s": round(pen, 3),
        "corrected_time_s": _r(corrected),
        "dq": bool(dq),
        "dq_reason": "; ".join(dq),
        "unsafe_stop": unsafe,
        "points": round(points, 2),
        "points_max": formula.points_max,
        "t_min_s": _r(t_min),
        "t_max_s": _r(t_max),
        "t_min_from": _t_min_from(best_time_s, t_min),
    }


def _t_min_from(best_time_s: float | None, t_min: float | None) -> str:
    if best_time_s is None:
        return "this run (no other team's time given)"
    return "the given best time" if t_min == best_time_s else "this run (faster than the best given)"


def _points(f: Formula, t_team: float, t_min: float,
            lap_length_m: float | None) -> tuple[float, float]:
    """(points, Tmax) for corrected time ``t_team`` against the fastest ``t_min`` (s)."""
    p_max = f.points_max
    if f.kind == "autocross":
        if not lap_length_m:
            raise ValueError("the autocross score needs the lap length")
        t_max = lap_length_m / AUTOCROSS_TMAX_SPEED
        if t_team >= t_max or t_min >= t_max:
            return 0.1 * p_max, t_max
        return 0.9 * p_max * (t_max - t_team) / (t_max - t_min) + 0.1 * p_max, t_max
    t_max = f.tmax_factor * t_min
    t = min(t_team, t_max)
    if f.kind == "trackdrive":
        return 0.75 * p_max * (t_max / t - 1.0), t_max
    p_min = f.points_min_share * p_max
    return (p_max - p_min) * ((t_max - t) / (t_max - t_min)) ** 2 + p_min, t_max


def _r(x: float | None) -> float | None:
    return None if x is None else round(x, 3)


def score_table(score: dict) -> str:
    """The score as a Markdown table (one row per lap, then the totals)."""
    oc = score["penalty_per_off_course_s"]
    lines = [
        f"# {score['mission']}: {score['points']:.2f} of {score['points_max']:.0f} points",
        "",
        f"Rules: {score['rules']}. Penalties: {score['penalty_per_cone_s']:g} s per cone, "
        + (f"{oc:g} s per off course." if oc is not None else "off course is a DQ."),
        "",
        "| lap | time (s) | timed | cones | off course | penalty (s) |",
        "|---:|---:|:---:|---:|---:|---:|",
    ]
    for r in score["laps"]:
        lines.append(f"| {r['index']} | {r['time_s']:.3f} | {'yes' if r['timed'] else 'no'} | "
                     f"{r['cones']} | {r['off_course']} | {r['penalty_s']:.1f} |")

    def s(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f} s"

    lines += [
        "",
        f"- run time: {s(score['run_time_s'])}"
        + (" (mean of the timed laps)" if score["mission"] == "skidpad" else ""),
        f"- penalties: {score['penalties_s']:.3f} s ({score['cones']} cones, "
        f"{score['off_course']} off course)",
        f"- corrected time: {s(score['corrected_time_s'])}",
        f"- Tmin {s(score['t_min_s'])} from {score['t_min_from']}, Tmax {s(score['t_max_s'])}",
        f"- DQ: {score['dq_reason'] or 'no'}",
        f"- points: {score['points']:.2f} / {score['points_max']:.0f}",
        "",
    ]
    return "\n".join(lines)
