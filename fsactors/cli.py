"""The ``fsactors`` command."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Formula Student Driverless AS on Ray actors: run missions, check graphs.")


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


@app.command()
def start(
    mission: str = typer.Option("skidpad", help="acceleration|skidpad|autocross|trackdrive|ebs_test|inspection"),
    track: Optional[str] = typer.Option(None, help="track file (EUFS CSV, FSSIM/PacSim YAML), "
                                                   "skidpad, acceleration or generated[:SEED]"),
    seed: int = typer.Option(0, help="seed of sensor noise and generated tracks"),
    out: Optional[Path] = typer.Option(None, help="output folder (default runs/<timestamp>/)"),
    hardware: str = typer.Option("sim", help="sim (simulator) or car (real drivers)"),
    perception: str = typer.Option("model", help="model (modelled cone perception) or vision "
                                   "(inspection perceives nothing: either runs it)"),
    clock: str = typer.Option("lockstep", help="lockstep (simulated time) or wall"),
    fault: list[str] = typer.Option([], help="inject NODE:crash|hang|nan@SECONDS or sim:gnss_dropout|can_burst@START+SECONDS (repeatable)"),
    address: Optional[str] = typer.Option(None, help="join a running Ray cluster at HOST:PORT"),
    max_time: Optional[float] = typer.Option(None, help="stop after this many run seconds"),
    trace: bool = typer.Option(False, help="write a digest of every message to trace.json"),
    record: bool = typer.Option(True, help="record every topic to run.mcap (opens in Foxglove)"),
    dashboard: bool = typer.Option(False, help="serve the health dashboard on 127.0.0.1"),
    dashboard_port: int = typer.Option(8600, help="port of the dashboard and its /api/health"),
    linger: float = typer.Option(0.0, help="keep the dashboard up this many seconds after the run"),
    graph: Optional[Path] = typer.Option(None, help="run this graph file instead of the mission's"),
    quiet: bool = typer.Option(False, help="no progress output"),
) -> None:
    """Run a mission and write report.json to the output folder."""
    from rich.console import Console

    from fsactors.runtime.mission_run import RunError, RunOptions, run_mission
    from fsactors.runtime.ray_host import init_ray

    console = Console(stderr=True)
    tty = console.is_terminal
    last = [-1e9]

    def progress(p: dict) -> None:
        if quiet or (not tty and p["t"] - last[0] < 5.0):
            return
        last[0] = p["t"]
        line = (f"t={p['t']:7.2f} s  AS={p['as']:<9} {p['substate']:<8} lap={p['lap']:<2} "
                f"v={p['speed']:5.2f} m/s")
        console.print(line, end="\r" if tty else "\n", highlight=False)

    opts = RunOptions(mission=mission, track=track, seed=seed, out=out, hardware=hardware,
                      perception=perception, clock=clock, faults=tuple(fault), address=address,
                      max_time_s=max_time, trace=trace, record=record, graph_file=graph,
                      dashboard=dashboard, dashboard_port=dashboard_port,
                      dashboard_linger_s=linger)
    try:
        if address:
            try:
                init_ray(address=address)
            except Exception as e:  # noqa: BLE001 - any failure to join is the same to the user
                _fail(f"cannot reach the Ray cluster at {address}: {e}")
        report = run_mission(opts, progress)
    except RunError as e:
        _fail(str(e))
    except FileNotFoundError as e:
        _fail(str(e))
    if not quiet:
        console.print()
    if dashboard:
        typer.echo(f"dashboard was at http://127.0.0.1:{dashboard_port}/", err=True)
    summary = {k: report[k] for k in ("mission", "completed", "final_as_state", "laps", "cones_hit",
                                      "off_course", "ebs_triggered", "ebs_reaction_ms",
                                      "sim_time_s", "wall_time_s", "realtime_factor")}
    typer.echo(json.dumps(summary, indent=1))
    raise typer.Exit(0 if report["completed"] else 1)


@app.command()
def missions() -> None:
    """List the missions and their graph files."""
    from fsactors.runtime.config import list_missions, mission_path

    for m in list_missions():
        typer.echo(f"{m:<14} {mission_path(m)}")


@app.command()
def validate(file: Path) -> None:
    """Check a graph file; print one line per problem and exit 2 if there is any."""
    from fsactors.runtime.config import ConfigError, load_graph

    try:
        g = load_graph(file)
    except ConfigError as e:
        for p in e.problems:
            typer.echo(p, err=True)
        raise typer.Exit(2)
    typer.echo(f"{file}: ok ({len(g.order)} nodes in {len(g.groups)} actors: {', '.join(g.order)})")


@app.command()
def health(
    address: str = typer.Option("127.0.0.1:8600", help="the dashboard of a running system"),
    as_json: bool = typer.Option(False, "--json", help="print the raw JSON"),
) -> None:
    """Print the health of a running system (what the dashboard shows) in the terminal."""
    import urllib.error
    import urllib.request

    url = f"http://{address}/api/health"
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            snap = json.loads(r.read())
    except (urllib.error.URLError, OSError) as e:
        _fail(f"no fsactors dashboard at {address} ({e}); start one with 'fsactors start --dashboard'")
    if as_json:
        typer.echo(json.dumps(snap, indent=1))
        return
    from rich.console import Console

    from fsactors.runtime.dashboard import format_health_table

    Console().print(format_health_table(snap))


@app.command("replay")
def replay_cmd(
    recording: Path,
    replace: str = typer.Option("sim", help="nodes whose recorded outputs stand in for them"),
    out: Optional[Path] = typer.Option(None, help="folder for replay.mcap (default beside it)"),
) -> None:
    """Re-run a recorded lockstep run with some nodes replaced by their recording; compare."""
    from fsactors.runtime.replay import ReplayError, replay

    try:
        res = replay(recording, tuple(n for n in replace.split(",") if n), out)
    except ReplayError as e:
        _fail(str(e))
    for topic, d in res.topics.items():
        verdict = "identical" if d.first_difference is None else f"differs from #{d.first_difference}"
        typer.echo(f"{topic:<28} {d.recorded:>7} recorded {d.replayed:>7} replayed  {verdict}")
    typer.echo(f"{res.steps} steps; {'all outputs reproduced' if res.identical else 'outputs differ'}")
    raise typer.Exit(0 if res.identical else 1)


@app.command()
def dashboard(
    address: str = typer.Option(..., help="the Ray cluster (HOST:PORT of its GCS)"),
    port: int = typer.Option(8600, help="where to serve the dashboard (127.0.0.1)"),
) -> None:
    """Serve the health dashboard for a running cluster (its actors, from Ray's state API)."""
    import time as _time

    from fsactors.runtime.dashboard import Dashboard
    from fsactors.runtime.health_view import ClusterView
    from fsactors.runtime.ray_host import init_ray

    try:
        init_ray(address=address)
    except Exception as e:  # noqa: BLE001 - any failure to join is the same to the user
        _fail(f"cannot reach the Ray cluster at {address}: {e}")
    try:
        dash = Dashboard(ClusterView().snapshot, port=port).start()
    except OSError as e:
        _fail(f"cannot serve on 127.0.0.1:{port}: {e}")
    typer.echo(f"dashboard: {dash.url}  (Ctrl-C to stop)")
    try:
        while True:
            _time.sleep(1.0)
    except KeyboardInterrupt:
        dash.stop()


def main() -> None:
    app()


if __name__ == "__main__":
    sys.exit(app())
