"""A campaign's runs as Ray tasks: each run one task (``num_cpus=1``) in its own folder, as many
at once as the cluster has CPUs (or ``jobs``), each stopped after its wall-clock timeout; a run
that raises, whose process dies, that overruns its timeout or whose node is lost becomes a row
with ``status: failed`` and the reason, and the campaign goes on.

Every finished row is appended to the campaign's journal at once (``results.jsonl``), so a
campaign that is interrupted or killed keeps what it ran; resumed, it runs only the runs that
have no row.
"""

from __future__ import annotations

import json
import shutil
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from fsactors.campaign.expand import Run

SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass(frozen=True)
class RunSettings:
    """What every run of a campaign shares. ``record``: ``failed`` (keep run.mcap of a failed
    run only), ``none``, ``all``; ``max_time_s``: run seconds, None: the mission's own;
    ``trace``: write trace.json (message digests)."""

    out: str
    record: str = "failed"
    max_time_s: float | None = None
    trace: bool = False


def run_row(run: Run) -> dict[str, Any]:
    """The columns that name a run (the first of its row)."""
    return {"run_id": run.id, "mission": run.mission, "track": run.label,
            "track_file": run.track if run.track != run.label else "", "seed": run.seed,
            "perception": run.perception, "params": dict(run.params), "faults": list(run.faults),
            "sets": list(run.setup), "runtime": run.runtime}


def verdict(run: Run, report: dict[str, Any]) -> str:
    """Why a run that ran to its end did not pass ("" if it did): a run without faults must
    complete its mission; one with faults must complete it or end in the EBS."""
    if report.get("completed"):
        return ""
    if run.faults and report.get("ebs_triggered"):
        return ""
    why = report.get("dnf_reason") or report.get("emergency_reason") or ""
    return f"not completed (AS {report.get('final_as_state')}{': ' + why if why else ''})"


def disk_bytes(folder: Path) -> int:
    """Bytes the files under ``folder`` take (0 if it is gone)."""
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else 0


def _where() -> str:
    """The Ray node this runs on ("" outside Ray)."""
    import ray

    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""


def execute(run: Run, settings: RunSettings) -> dict[str, Any]:
    """Run ``run`` here (a Ray task's body) and return its row: the run's columns, ``status``
    (``ok`` | ``failed``), ``reason``, ``wall_s``, ``disk_bytes``, ``node``, then every figure of
    its report.json. Its run.mcap stays only where ``settings.record`` says."""
    from fsactors.app.mission_run import RunError, RunOptions, run_mission

    folder = Path(settings.out) / run.folder
    shutil.rmtree(folder, ignore_errors=True)  # a run started before (resume): from scratch
    folder.mkdir(parents=True)
    t0 = time.perf_counter()
    report: dict[str, Any] = {}
    reason = ""
    try:
        report = run_mission(RunOptions(
            mission=run.mission, track=run.track, seed=run.seed, perception=run.perception,
            sets=run.sets, faults=run.faults, out=folder, max_time_s=settings.max_time_s,
            record=settings.record != "none", trace=settings.trace, runtime=run.runtime))
    except RunError as e:
        reason = f"error: {e}"
    except Exception as e:  # noqa: BLE001 - a run's crash is a result of the campaign
        where = traceback.extract_tb(e.__traceback__)[-1]
        reason = f"crash: {type(e).__name__}: {e} ({Path(where.filename).name}:{where.lineno})"
    wall = time.perf_counter() - t0
    outcome = verdict(run, report) if report else ""
    if not keep_recording(settings.record, not reason, not outcome):
        (folder / "run.mcap").unlink(missing_ok=True)
    return {**run_row(run), "status": "failed" if reason else "ok", "reason": reason,
            "passed": bool(report) and not outcome, "verdict": outcome,
            "wall_s": round(wall, 3), "disk_bytes": disk_bytes(folder), "node": _where(),
            "folder": run.folder, **{_RENAMED.get(k, k): v for k, v in report.items() if k not in _NAMED}}


def keep_recording(record: str, ok: bool, passed: bool) -> bool:
    """Whether a run keeps its run.mcap: ``all``; ``failed``: a run that failed or did not
    pass (to replay it); ``none`` records nothing."""
    return record == "all" or (record == "failed" and not (ok and passed))


_NAMED = frozenset(("mission", "track", "seed"))  # a report's keys the run's columns hold
_RENAMED = {"faults": "fault_effects"}  # the report's faults (with their effect) beside the run's


def failed_row(run: Run, settings: RunSettings, reason: str, wall_s: float) -> dict[str, Any]:
    """The row of a run that gave none (its process or node died, it overran its timeout)."""
    folder = Path(settings.out) / run.folder
    return {**run_row(run), "status": "failed", "reason": reason, "passed": False,
            "verdict": "", "wall_s": round(wall_s, 3), "disk_bytes": disk_bytes(folder),
            "node": "", "folder": run.folder}


def ray_failure(e: BaseException) -> str:
    """A failed task's reason, from what Ray raised."""
    import ray.exceptions as rex

    if isinstance(e, rex.WorkerCrashedError):
        return "lost worker: the run's process died"
    if isinstance(e, (rex.NodeDiedError, rex.OwnerDiedError, rex.ObjectLostError)):
        return f"lost node: {type(e).__name__}"
    if isinstance(e, rex.RayTaskError):
        return f"crash: {type(e.cause).__name__ if e.cause else 'RayTaskError'}: {e.cause or e}"
    return f"crash: {type(e).__name__}: {e}"


class Journal:
    """The rows as they finish, one JSON object a line, appended and flushed at once."""

    def __init__(self, path: Path):
        self.path = path

    def load(self) -> dict[str, dict[str, Any]]:
        """run_id → row (the last for an id); a half-written last line (a kill) is skipped."""
        rows: dict[str, dict[str, Any]] = {}
        if not self.path.is_file():
            return rows
        for line in self.path.read_text().splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            rows[row["run_id"]] = row
        return rows

    def append(self, row: dict[str, Any]) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(row, default=str) + "\n")

    def reset(self) -> None:
        self.path.unlink(missing_ok=True)


@dataclass
class Progress:
    """What the progress line shows."""

    total: int
    done: int = 0
    failed: int = 0
    running: int = 0
    eta_s: float | None = None
    last: dict[str, Any] | None = None


@dataclass
class Runner:
    """Runs ``runs`` as Ray tasks of ``task(run, settings)`` (default :func:`execute`) on the
    Ray this process has joined; ``jobs``: runs at once (default: the cluster's CPUs)."""

    runs: list[Run]
    settings: RunSettings
    journal: Journal
    timeout_s: float = 600.0
    jobs: int | None = None
    task: Callable[[Run, RunSettings], dict[str, Any]] = execute
    on_progress: Callable[[Progress], None] | None = None
    signal: str | None = None  # the signal that stopped the campaign
    rows: list[dict[str, Any]] = field(default_factory=list)  # this session's

    def run(self) -> list[dict[str, Any]]:
        """Run every run (in order, ``jobs`` at once); returns their rows as they finished. A
        SIGINT or SIGTERM stops it: the runs in flight are cancelled and get no row."""
        import ray

        remote = ray.remote(num_cpus=1, max_retries=0)(self.task)
        capacity = self.jobs or max(1, int(ray.cluster_resources().get("CPU", 1)))
        todo = list(self.runs)
        flight: dict[Any, tuple[Run, float]] = {}
        prog = Progress(total=len(todo))
        t0 = time.monotonic()
        previous = self._catch_signals()
        try:
            while (todo or flight) and self.signal is None:
                while todo and len(flight) < capacity:
                    run = todo.pop(0)
                    ref = remote.options(scheduling_strategy="SPREAD").remote(run, self.settings)
                    flight[ref] = (run, time.monotonic())
                prog.running = len(flight)
                self._show(prog)
                ready, _ = ray.wait(list(flight), num_returns=1, timeout=0.5)
                now = time.monotonic()
                for ref in ready:
                    run, started = flight.pop(ref)
                    try:
                        row = ray.get(ref)
                    except Exception as e:  # noqa: BLE001 - the task's failure is the row
                        row = failed_row(run, self.settings, ray_failure(e), now - started)
                    self._finish(row, prog, t0, len(todo) + len(flight))
                for ref, (run, started) in list(flight.items()):
                    if now - started > self.timeout_s:  # hung: stop its process
                        ray.cancel(ref, force=True)
                        del flight[ref]
                        row = failed_row(run, self.settings,
                                         f"timeout: still running after {self.timeout_s:g} s", now - started)
                        self._finish(row, prog, t0, len(todo) + len(flight))
        finally:
            for ref in flight:  # interrupted: these get no row (a resume runs them)
                ray.cancel(ref, force=True)
            self._restore_signals(previous)
        prog.running = 0
        self._show(prog)
        return self.rows

    def _finish(self, row: dict[str, Any], prog: Progress, t0: float, left: int) -> None:
        self.journal.append(row)
        self.rows.append(row)
        prog.done += 1
        prog.failed += row["status"] != "ok"
        prog.last = row
        prog.eta_s = (time.monotonic() - t0) / prog.done * left
        self._show(prog)

    def _show(self, prog: Progress) -> None:
        if self.on_progress is not None:
            self.on_progress(prog)

    def _catch_signals(self) -> dict[int, Any]:
        if threading.current_thread() is not threading.main_thread():
            return {}

        def stop(signum: int, frame: Any) -> None:
            self.signal = signal.Signals(signum).name

        return {s: signal.signal(s, stop) for s in SIGNALS}

    @staticmethod
    def _restore_signals(previous: dict[int, Any]) -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)
