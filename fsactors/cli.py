"""The ``fsactors`` command. Every error in its input is one line on stderr, ``error: <option or
file and field>: <what is wrong>``, and exit status 2, before anything starts."""

from __future__ import annotations

import json
import signal
import sys
import time
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import typer
from typer.core import TyperGroup

from fsactors.app.cli_values import host_port
from fsactors.app.cluster_commands import app as cluster_app
from fsactors.app.help_format import PlainCommand
from fsactors.app.track_commands import app as track_app

if TYPE_CHECKING:
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import GraphRequest

class _OneLineErrors(TyperGroup):
    """Usage errors (an unknown option, a value outside its range or choices) as one line and
    exit 2, like every other error of the command, instead of typer's usage box."""

    def main(self, *args: Any, standalone_mode: bool = True, **extra: Any) -> Any:
        try:
            rv = super().main(*args, standalone_mode=False, **extra)
        except typer.TyperException as e:  # typer's click: UsageError, BadParameter, ...
            if type(e).__name__ == "NoArgsIsHelpError":  # as typer tells it apart: the help
                e.show()
            else:
                typer.echo(f"error: {_one_line(e)}", err=True)
            rv = e.exit_code
        except typer.Abort:
            typer.echo("aborted", err=True)
            rv = 1
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


def _one_line(e: typer.TyperException) -> str:
    """``<option>: <what is wrong>`` for a bad value, typer's own message otherwise."""
    param = getattr(e, "param", None)
    if isinstance(e, typer.BadParameter) and param is not None and e.message:
        name = param.opts[0] if param.param_type_name == "option" else param.human_readable_name
        msg = f"{name}: {e.message.removeprefix('Value error, ')}"  # pydantic's, via typer
    else:
        msg = e.format_message()
    return " ".join(msg.split())


def _add_config_dirs(dirs: Optional[list[Path]]) -> None:
    """``--config-dir``: searched before FSACTORS_CONFIG_PATH and the package's configs (the
    first given first)."""
    from fsactors.configs import add_config_dir

    for d in reversed(dirs or []):
        add_config_dir(d)


def _mission_name(value: str) -> str:
    """A mission on the config search path (read after ``--config-dir``, an eager option)."""
    from fsactors.graph.loader import list_missions

    known = list_missions()
    if value not in known:
        raise typer.BadParameter(f"{value!r} is not one of {', '.join(map(repr, known))}")
    return value


def _complete_mission(incomplete: str) -> list[str]:
    """Shell completion of ``--mission``: the missions on the config search path."""
    from fsactors.graph.loader import list_missions

    return [m for m in list_missions() if m.startswith(incomplete)]


CONFIG_DIR_OPTION = typer.Option(
    None, "--config-dir", exists=True, file_okay=False, is_eager=True, callback=_add_config_dirs,
    metavar="DIR",
    help="a folder of own missions, overlays, vehicles, cameras, tracks (repeatable; searched "
         "before FSACTORS_CONFIG_PATH and the package's configs)")
SET_OPTION = typer.Option([], "--set", metavar="NODE.PARAM=VALUE",
                          help="override a parameter (or a node field) of the graph (repeatable)")
CAR_OPTION = typer.Option(None, "--car", metavar="NAME|PATH",
                          help="with --hardware car: the car file (cars/NAME.yaml or a path; "
                               "default ads-dv): CAN bus, ports, camera, IMU mounting")


class Hardware(str, Enum):
    sim = "sim"
    car = "car"


class Perception(str, Enum):
    model = "model"
    vision = "vision"


class Clock(str, Enum):
    lockstep = "lockstep"
    wall = "wall"


EXAMPLES = """Examples:

\b
  fsactors start                       # the skidpad in simulation
  fsactors start --mission trackdrive --track generated:7 --seed 3
  fsactors start --mission autocross --track my_track.csv --best-time 28.4
  fsactors track convert track.csv track.yaml --to pacsim
  fsactors track generate --seed 5 --kind autocross track.csv
  fsactors validate skidpad --set planner.v_max=8
  fsactors --install-completion        # Tab completion in this shell"""

# Plain help (click's layout, not typer's rich panels): one option a line with its help beside
# it, readable at 80 columns; every value option names its metavar (no <str>/<bool> labels).
app = typer.Typer(cls=_OneLineErrors, add_completion=True, no_args_is_help=True,
                  rich_markup_mode=None, epilog=EXAMPLES,
                  help="Formula Student Driverless AS on Ray actors: run missions, check graphs, "
                       "convert tracks.")


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


START_EXAMPLES = """Examples:

\b
  fsactors start --mission acceleration --quiet
  fsactors start --mission trackdrive --track generated:7 --seed 3
  fsactors start --mission skidpad --fault ekf:crash@12 --no-record
  fsactors start --mission autocross --best-time 28.4 --json"""


@app.command(cls=PlainCommand, epilog=START_EXAMPLES,
             short_help="Run a mission; print its summary.")
def start(
    mission: str = typer.Option("skidpad", callback=_mission_name, metavar="NAME",
                                autocompletion=_complete_mission,
                                help="acceleration, skidpad, autocross, trackdrive, ebs_test, "
                                     "inspection, or one of --config-dir (see 'fsactors "
                                     "missions')"),
    track: Optional[str] = typer.Option(None, metavar="FILE|NAME",
                                        help="a track file (EUFS or FSDS CSV, FSSIM or PacSim "
                                             "YAML), skidpad, acceleration or generated[:SEED]"),
    seed: int = typer.Option(0, min=0, metavar="N",
                             help="seed of sensor noise and generated tracks"),
    out: Optional[Path] = typer.Option(None, metavar="DIR",
                                       help="output folder (default runs/<timestamp>/)"),
    hardware: Hardware = typer.Option(Hardware.sim, metavar="sim|car",
                                      help="sim (simulator) or car (real drivers)"),
    car: Optional[str] = CAR_OPTION,
    perception: Perception = typer.Option(Perception.model, metavar="model|vision",
                                          help="model (modelled cone perception) or vision "
                                               "(inspection perceives nothing: either runs it)"),
    clock: Clock = typer.Option(Clock.lockstep, metavar="lockstep|wall",
                                help="lockstep (simulated time) or wall"),
    fault: list[str] = typer.Option(
        [], metavar="FAULT", help="inject a fault (repeatable): NODE:KIND@SECONDS with KIND "
        "crash, hang or nan, or sim:KIND@START+SECONDS with KIND gnss_dropout or can_burst"),
    address: Optional[str] = typer.Option(None, parser=host_port, metavar="HOST:PORT",
                                          help="join a running Ray cluster at HOST:PORT"),
    max_time: Optional[float] = typer.Option(None, metavar="SECONDS",
                                             help="stop after this many run seconds (> 0)"),
    trace: bool = typer.Option(False, help="write a digest of every message to trace.json"),
    record: bool = typer.Option(True, help="record every topic to run.mcap (opens in Foxglove)"),
    foxglove: Optional[int] = typer.Option(None, min=1, max=65535, metavar="PORT",
                                           help="serve the run live to Foxglove at "
                                                "ws://127.0.0.1:PORT (e.g. 8765)"),
    dashboard: bool = typer.Option(False, help="serve the health dashboard on 127.0.0.1"),
    dashboard_port: int = typer.Option(8600, min=1, max=65535, metavar="PORT",
                                       help="port of the dashboard and its /api/health"),
    linger: float = typer.Option(0.0, metavar="SECONDS",
                                 help="keep the dashboard up this long after the run (>= 0)"),
    graph: Optional[Path] = typer.Option(None, metavar="FILE",
                                         help="run this graph file instead of the mission's"),
    best_time: Optional[float] = typer.Option(
        None, metavar="SECONDS", help="the fastest team's corrected time, for the FS points "
        "(default: this run's own time is the best)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress output"),
    as_json: bool = typer.Option(False, "--json",
                                 help="print the summary as JSON instead of the table"),
    sets: list[str] = SET_OPTION,
    config_dir: Optional[list[Path]] = CONFIG_DIR_OPTION,
) -> None:
    """Run a mission; write report.json, score.md, report.png and run.mcap to the output
    folder and print a summary."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.app.preflight import start_problems

    opts = RunOptions(mission=mission, track=track, seed=seed,
                      out=out or Path("runs") / time.strftime("%Y%m%d-%H%M%S"),
                      hardware=hardware.value, car=car, perception=perception.value,
                      clock=clock.value,
                      faults=tuple(fault), address=address, max_time_s=max_time, trace=trace,
                      record=record, foxglove_port=foxglove, graph_file=graph,
                      dashboard=dashboard,
                      dashboard_port=dashboard_port, dashboard_linger_s=linger, sets=tuple(sets),
                      best_time_s=best_time)
    problems = start_problems(opts)
    for p in problems:
        typer.echo(f"error: {p}", err=True)
    if problems:
        raise typer.Exit(2)
    _run(opts, quiet, as_json)


def _run(opts: RunOptions, quiet: bool, as_json: bool = False) -> None:
    """Start the checked run (this is where Ray starts), show its progress, print the summary."""
    from rich.console import Console

    from fsactors.app.mission_run import RunError, run_mission
    from fsactors.recording.layout import LAYOUT_FILE
    from fsactors.runtime.ray_host import init_ray
    from fsactors.runtime.session import own_session

    own_session()  # before Ray starts: a CPU share of the run's own (runtime/session.py)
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

    if opts.foxglove_port is not None and not quiet:
        console.print(f"live in Foxglove: open a WebSocket connection to "
                      f"ws://127.0.0.1:{opts.foxglove_port} (layout: {LAYOUT_FILE})",
                      highlight=False)
    try:
        if opts.address:
            try:
                init_ray(address=opts.address)
            except Exception as e:  # noqa: BLE001 - any failure to join is the same to the user
                _fail(f"--address: cannot reach the Ray cluster at {opts.address}: {e}")
        report = run_mission(opts, progress)
    except RunError as e:
        _fail(str(e))
    if not quiet:
        console.print()
    if opts.dashboard:
        typer.echo(f"dashboard was at http://127.0.0.1:{opts.dashboard_port}/", err=True)
    from fsactors.app.run_summary import file_lines, run_files, summary, summary_json

    files = run_files(opts.out.resolve())
    if as_json:
        typer.echo(json.dumps(summary_json(report, files), indent=1))
    else:
        out = Console()
        for part in summary(report, files):
            out.print(part)
        for line in file_lines(files):
            out.print(line, soft_wrap=True, highlight=False)
    if report["interrupted"]:  # the shell's code for a command ended by that signal
        raise typer.Exit(128 + signal.Signals[report["interrupted"]["signal"]].value)
    raise typer.Exit(0 if report["completed"] else 1)


@app.command(cls=PlainCommand)
def missions(config_dir: Optional[list[Path]] = CONFIG_DIR_OPTION) -> None:
    """List the missions and their graph files."""
    from fsactors.graph.loader import list_missions, mission_path

    for m in list_missions():
        typer.echo(f"{m:<14} {mission_path(m)}")


def _graph_request(graph: str, perception: Perception, sets: list[str],
                   hardware: Hardware = Hardware.sim, car: str | None = None) -> GraphRequest:
    """A mission name, else a graph file (with its own ``mission``, or none), as ``start`` builds it."""
    from fsactors.graph.loader import GraphRequest, list_missions

    how = dict(perception=perception.value, sets=tuple(sets), hardware=hardware.value, car=car)
    if graph in list_missions():
        return GraphRequest(mission=graph, **how)
    if not Path(graph).is_file():
        _fail(f"{graph}: neither a mission (see 'fsactors missions') nor a graph file")
    return GraphRequest(mission="", graph_file=Path(graph), **how)


@app.command(cls=PlainCommand, short_help="Check a graph as 'start' resolves it.")
def validate(
    graph: str = typer.Argument(..., metavar="MISSION|FILE", help="a mission or a graph file"),
    perception: Perception = typer.Option(Perception.model, metavar="model|vision",
                                          help="model or vision"),
    hardware: Hardware = typer.Option(Hardware.sim, metavar="sim|car",
                                      help="sim (simulator) or car (real drivers)"),
    car: Optional[str] = CAR_OPTION,
    sets: list[str] = SET_OPTION,
    config_dir: Optional[list[Path]] = CONFIG_DIR_OPTION,
) -> None:
    """Check a graph as 'start' resolves it (its mission's nodes, the overlays, --set, the
    track and layout files it names); one line per problem and exit 2 if there is any."""
    from fsactors.app.preflight import validate_problems

    g, problems = validate_problems(_graph_request(graph, perception, sets, hardware, car))
    for p in problems:
        typer.echo(f"error: {p}", err=True)
    if g is None:
        raise typer.Exit(2)
    typer.echo(f"{graph}: ok ({len(g.order)} nodes in {len(g.groups)} actors: {', '.join(g.order)})")


@app.command(cls=PlainCommand, short_help="Where a parameter's value comes from.")
def explain(
    graph: str = typer.Argument(..., metavar="MISSION|FILE", help="a mission or a graph file"),
    key: str = typer.Argument(..., metavar="NODE.PARAM", help="e.g. planner.v_max"),
    perception: Perception = typer.Option(Perception.model, metavar="model|vision",
                                          help="model or vision"),
    sets: list[str] = SET_OPTION,
    config_dir: Optional[list[Path]] = CONFIG_DIR_OPTION,
) -> None:
    """Print a parameter's value in the graph 'start' runs and where it comes from (file and
    line, the option that set it, or its default in the node's code)."""
    from fsactors.graph.loader import explain as explain_value
    from fsactors.graph.spec import ConfigError

    try:
        value, origin = explain_value(_graph_request(graph, perception, sets), key)
    except ConfigError as e:
        _fail(e.problems[0])
    typer.echo(f"{key} = {value!r}  ({origin})")


@app.command(cls=PlainCommand, short_help="List the node kinds.")
def nodes(kind: Optional[str] = typer.Argument(None, metavar="KIND",
                                               help="one kind in detail (a name or "
                                                    "package.module:Class)")) -> None:
    """List the node kinds (built in and from installed packages) with their inputs, outputs and
    parameters."""
    from rich.console import Console

    from fsactors.actors import NodeKindError
    from fsactors.actors.catalog import describe, detail, overview

    if kind is None:
        Console().print(overview())
        return
    try:
        info = describe(kind)
    except NodeKindError as e:
        _fail(str(e))
    Console().print(*detail(info))


@app.command(cls=PlainCommand, short_help="Print a running system's health.")
def health(
    address: str = typer.Option("127.0.0.1:8600", parser=host_port, metavar="HOST:PORT",
                                help="the dashboard of a running system"),
    as_json: bool = typer.Option(False, "--json", help="print the raw JSON"),
) -> None:
    """Print the health of a running system (what the dashboard shows) in the terminal."""
    import urllib.error
    import urllib.request

    url = f"http://{address}/api/health"
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            snap = json.loads(r.read())
    except (urllib.error.URLError, OSError, ValueError) as e:  # ValueError: not JSON, bad URL
        _fail(f"--address: no fsactors dashboard at {address} ({e}); start one with 'fsactors start --dashboard'")
    if as_json:
        typer.echo(json.dumps(snap, indent=1))
        return
    from rich.console import Console

    from fsactors.dashboard.server import format_health_table

    Console().print(format_health_table(snap))


@app.command("replay", cls=PlainCommand, short_help="Re-run a recording; compare the outputs.")
def replay_cmd(
    recording: Path = typer.Argument(..., metavar="RUN.MCAP", help="the recording of a run"),
    replace: str = typer.Option("sim", metavar="NODE[,NODE...]",
                                help="nodes whose recorded outputs stand in for them"),
    out: Optional[Path] = typer.Option(None, metavar="DIR",
                                       help="folder for replay.mcap (default beside it)"),
) -> None:
    """Re-run a recorded lockstep run with some nodes replaced by their recording; compare."""
    from fsactors.recording.replay import ReplayError, replay

    try:
        res = replay(recording, tuple(n for n in replace.split(",") if n), out)
    except ReplayError as e:
        _fail(str(e))
    for topic, d in res.topics.items():
        verdict = "identical" if d.first_difference is None else f"differs from #{d.first_difference}"
        typer.echo(f"{topic:<28} {d.recorded:>7} recorded {d.replayed:>7} replayed  {verdict}")
    typer.echo(f"{res.steps} steps; {'all outputs reproduced' if res.identical else 'outputs differ'}")
    raise typer.Exit(0 if res.identical else 1)


@app.command("export-ros2", cls=PlainCommand,
             short_help="Export a recording as a ROS 2 bag.")
def export_ros2_cmd(
    recording: Path = typer.Argument(..., metavar="RUN.MCAP", help="a run's recording"),
    out: Optional[Path] = typer.Option(None, metavar="DIR",
                                       help="the bag folder (default: ros2/ beside the recording)"),
) -> None:
    """Write a recording's IMU, GNSS, odometry, /tf, cones and commands as a ROS 2 bag (CDR in
    MCAP, with rosbag2's metadata.yaml) for 'ros2 bag play' and the ROS 2 tools."""
    from fsactors.recording.ros2 import Ros2ExportError, export_ros2

    try:
        res = export_ros2(recording, out)
    except Ros2ExportError as e:
        _fail(str(e))
    for topic, (type_name, n) in sorted(res.topics.items()):
        typer.echo(f"{topic:<24} {type_name:<40} {n:>7}")
    if res.source.truncated:
        typer.echo(f"warning: {recording} ends early (the run was killed?): exported up to its "
                   "last whole message", err=True)
    if res.source.bad:
        typer.echo(f"warning: {res.source.bad} undecodable records skipped", err=True)
    typer.echo(f"bag: {res.bag_dir}  (ros2 bag play {res.bag_dir} --clock)")


@app.command(cls=PlainCommand, short_help="Serve the health dashboard of a cluster.")
def dashboard(
    address: str = typer.Option(..., parser=host_port, metavar="HOST:PORT", help="the Ray cluster (HOST:PORT of its GCS)"),
    port: int = typer.Option(8600, min=1, max=65535, metavar="PORT",
                             help="where to serve the dashboard (127.0.0.1)"),
) -> None:
    """Serve the health dashboard for a running cluster (its actors, from Ray's state API)."""
    from fsactors.dashboard.server import Dashboard
    from fsactors.dashboard.health_view import ClusterView
    from fsactors.runtime.ray_host import init_ray

    try:
        init_ray(address=address)
    except Exception as e:  # noqa: BLE001 - any failure to join is the same to the user
        _fail(f"--address: cannot reach the Ray cluster at {address}: {e}")
    try:
        dash = Dashboard(ClusterView().snapshot, port=port).start()
    except OSError as e:
        _fail(f"--port: cannot serve on 127.0.0.1:{port}: {e}")
    typer.echo(f"dashboard: {dash.url}  (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        dash.stop()


app.add_typer(track_app, name="track")
app.add_typer(cluster_app, name="cluster")

from fsactors.campaign.command import campaign  # noqa: E402 - its module imports typer only

app.command(cls=PlainCommand, short_help="Run many missions as one campaign; one table.")(campaign)

from fsactors.hil.command import hil  # noqa: E402 - its module imports typer only

app.command(cls=PlainCommand, short_help="The simulator as the car, on its transports.")(hil)


def main() -> None:
    app(prog_name="fsactors")


if __name__ == "__main__":
    main()
