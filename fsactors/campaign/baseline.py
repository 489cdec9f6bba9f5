"""Regressions against an earlier campaign's ``results.csv``, run by run (the same run id: the
same mission, track, seed, perception, parameters and faults)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fsactors.campaign.results import read_csv

ESTOP_LIMIT_MS = 50.0  # fault -> E-stop (FS rules and the ADS-DV: the EBS within 50 ms)
LAP_TOLERANCE = 0.02  # a lap this much slower (fraction) than the baseline's is a regression


@dataclass(frozen=True)
class Regression:
    run_id: str
    what: str

    def __str__(self) -> str:
        return f"{self.run_id}: {self.what}"


def _laps(row: dict[str, Any]) -> list[float]:
    return [lap["time_s"] for lap in row.get("laps") or ()]


def compare_run(old: dict[str, Any], new: dict[str, Any], lap_tolerance: float = LAP_TOLERANCE) -> list[str]:
    """What got worse from ``old`` to ``new`` (rows of one run), a line each."""
    out = []
    unfinished = bool(old.get("completed") and not new.get("completed"))
    if unfinished:
        out.append(f"finished before, not now ({new.get('reason') or new.get('final_as_state')})")
    elif old.get("status") == "ok" and new.get("status") != "ok":
        out.append(f"failed now: {new.get('reason')}")
    before, now = old.get("cones_hit") or 0, new.get("cones_hit") or 0
    if now > before:
        out.append(f"new cone hit: {before} -> {now} cones")
    laps_old, laps_new = _laps(old), _laps(new)
    for i, (a, b) in enumerate(zip(laps_old, laps_new), 1):
        if b > a * (1 + lap_tolerance) + 1e-9:
            out.append(f"lap {i} slower: {a:.3f} -> {b:.3f} s (tolerance {lap_tolerance:.1%})")
    if len(laps_new) < len(laps_old) and not unfinished and new.get("status") == "ok":
        out.append(f"laps: {len(laps_old)} before, {len(laps_new)} now")
    ebs_old, ebs_new = old.get("ebs_reaction_ms"), new.get("ebs_reaction_ms")
    if ebs_new is not None and ebs_new > ESTOP_LIMIT_MS and (ebs_old is None or ebs_old <= ESTOP_LIMIT_MS):
        out.append(f"E-stop later than {ESTOP_LIMIT_MS:g} ms: {ebs_new:g} ms (before: {ebs_old})")
    elif ebs_old is not None and ebs_new is None and old.get("ebs_triggered") and new.get("status") == "ok":
        out.append(f"no E-stop now (before: after {ebs_old:g} ms)")
    return out


def compare(old_rows: list[dict[str, Any]], new_rows: list[dict[str, Any]],
            lap_tolerance: float = LAP_TOLERANCE) -> list[Regression]:
    """Every regression of ``new_rows`` against ``old_rows``, matched by run id (runs in only
    one of them are not compared)."""
    old = {r["run_id"]: r for r in old_rows}
    return [Regression(r["run_id"], what) for r in new_rows if r["run_id"] in old
            for what in compare_run(old[r["run_id"]], r, lap_tolerance)]


def load_baseline(path: Path) -> list[dict[str, Any]]:
    """The rows of a baseline results.csv; ValueError (one line) for a file that is not one."""
    try:
        with Path(path).open(newline="") as f:
            header = next(csv.reader(f), [])
        rows = read_csv(path)
    except OSError as e:
        raise ValueError(f"--baseline: cannot read {path}: {e.strerror or e}") from None
    except (UnicodeDecodeError, csv.Error):
        raise ValueError(f"--baseline: {path}: not a CSV text file") from None
    if "run_id" not in header:
        raise ValueError(f"--baseline: {path}: not a campaign's results.csv (no run_id column)")
    return rows
