"""``fsactors campaign SPEC.yaml``: expand and check the spec, run it on Ray (this machine, or a
cluster with ``--address``), show a live progress line, write the results and the summary, and
compare with ``--baseline``. Exit status: 0 every run ok and no regression, 1 a run failed or
regressed, 2 bad input, 128 + the signal when interrupted (``--resume`` continues)."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any, Optional

import typer

from fsactors.app.cli_values import host_port

RESULTS_JOURNAL = "results.jsonl"


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


def _address(value: Optional[str]) -> Optional[str]:
    """``HOST:PORT`` (port 1..65535), as ``fsactors start --address`` takes it."""
    return None if value is None else host_port(value)


def campaign(
    spec: Path = typer.Argument(..., metavar="SPEC.yaml",
                                help="the campaign file (YAML: missions, tracks, seeds, "
                                     "perception, params, faults, ...)"),
    out: Optional[Path] = typer.Option(None, metavar="DIR",
                                       help="results folder (default campaigns/<name>/)"),
    address: Optional[str] = typer.Option(None, callback=_address, metavar="HOST:PORT",
                                          help="run on the Ray cluster at HOST:PORT"),
    runtime: Optional[str] = typer.Option(None, metavar="auto|inprocess|actors",
                                          help="override the spec's runtime"),
    jobs: Optional[int] = typer.Option(None, min=1, metavar="N",
                                       help="runs at once (default: the cluster's CPUs)"),
    resume: bool = typer.Option(False, help="keep the runs already in --out, run the rest"),
    baseline: Optional[Path] = typer.Option(None, metavar="RESULTS.csv",
                                            help="an earlier results.csv: list the runs that got "
                                                 "worse, exit 1 if any"),
    lap_tolerance: float = typer.Option(0.02, min=0.0, metavar="FRACTION",
                                        help="a lap this fraction slower than the baseline's "
                                             "is a regression"),
    sets: list[str] = typer.Option([], "--set", metavar="NODE.PARAM=VALUE",
                                   help="override a parameter in every run (repeatable; not "
                                        "part of a run's name: compare with --baseline)"),
    trace: bool = typer.Option(False, help="each run writes trace.json (message digests)"),
    quiet: bool = typer.Option(False, help="no progress line"),
) -> None:
    """Run a campaign: every combination of a spec as Ray work, one results table."""
    from fsactors.campaign.baseline import compare, load_baseline
    from fsactors.campaign.expand import check_runs, expand
    from fsactors.campaign.runner import Journal, RunSettings, Runner
    from fsactors.campaign.results import write_results
    from fsactors.campaign.spec import RUNTIMES, load_spec
    from fsactors.graph.spec import ConfigError

    if runtime is not None and runtime not in RUNTIMES:
        _fail(f"--runtime: must be one of {', '.join(RUNTIMES)}, not {runtime!r}")
    try:
        sp = load_spec(spec)
        runs = expand(sp, spec.resolve().parent, runtime, tuple(sets))
    except ConfigError as e:
        for p in e.problems:
            typer.echo(f"error: {p}", err=True)
        raise typer.Exit(2)
    old = None
    if baseline is not None:
        try:
            old = load_baseline(baseline)
        except ValueError as e:
            _fail(str(e))
    problems = check_runs(runs)
    for p in problems:
        typer.echo(f"error: {p}", err=True)
    if problems:
        raise typer.Exit(2)
    folder = out or Path("campaigns") / sp.name
    try:
        (folder / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _fail(f"--out: cannot write to {folder}: {e.strerror or e}")
    journal = Journal(folder / RESULTS_JOURNAL)
    if not resume:
        journal.reset()
    kept = {k: r for k, r in journal.load().items() if k in {r.id for r in runs}}
    todo = [r for r in runs if r.id not in kept]
    typer.echo(f"campaign {sp.name}: {len(runs)} runs, {len(todo)} to run"
               + (f" ({len(kept)} kept from {folder})" if resume else "") + f"; results in {folder}",
               err=True)
    settings = RunSettings(out=str((folder / "runs").resolve()), record=sp.record,
                           max_time_s=sp.max_time_s, trace=trace)
    runner = Runner(todo, settings, journal, timeout_s=sp.timeout_s, jobs=jobs)
    _run_on_ray(runner, address, quiet)
    rows_by_id = {**kept, **{r["run_id"]: r for r in runner.rows}}
    rows = [rows_by_id[r.id] for r in runs if r.id in rows_by_id]
    meta = {"name": sp.name, "spec": str(spec), "finished": runner.signal is None,
            "written": time.strftime("%Y-%m-%d %H:%M:%S")}
    write_results(folder, rows, meta)
    failed = [r for r in rows if r["status"] != "ok"]
    for r in failed:
        typer.echo(f"FAILED {r['run_id']}: {r['reason']}", err=True)
    regressions = compare(old, rows, lap_tolerance) if old is not None else []
    for reg in regressions:
        typer.echo(f"REGRESSION {reg}", err=True)
    typer.echo(f"{len(rows)} of {len(runs)} runs: {len(rows) - len(failed)} ok, {len(failed)} failed"
               + (f", {len(regressions)} regressions against {baseline}" if old is not None else "")
               + f"; {folder / 'results.csv'}, {folder / 'summary.html'}")
    if runner.signal is not None:
        raise typer.Exit(128 + signal.Signals[runner.signal].value)
    raise typer.Exit(1 if failed or regressions else 0)


def _run_on_ray(runner: Any, address: Optional[str], quiet: bool) -> None:
    """Join (or start) Ray and run, with a live progress line on stderr."""
    from rich.console import Console
    from rich.live import Live

    from fsactors.runtime.ray_host import init_ray

    try:
        init_ray(address=address)
    except ConnectionError as e:
        _fail(f"--address: {e}")
    console = Console(stderr=True)
    if quiet or not console.is_terminal:  # a line per finished run
        shown = [0]

        def show(p: Any) -> None:
            if not quiet and p.done > shown[0]:
                shown[0] = p.done
                typer.echo(f"[{p.done}/{p.total}] {p.last['status']:6s} {p.last['run_id']} "
                           f"{p.last['wall_s']:.1f} s {p.last['reason']}".rstrip(), err=True)
        runner.on_progress = show
        runner.run()
        return
    with Live(console=console, refresh_per_second=4, transient=False) as live:
        def show(p: Any) -> None:
            eta = f"{p.eta_s / 60:.1f} min" if p.eta_s is not None else "-"
            live.update(f"done {p.done}/{p.total}  running {p.running}  "
                        f"[{'red' if p.failed else 'green'}]failed {p.failed}[/]  ETA {eta}")
        runner.on_progress = show
        runner.run()
