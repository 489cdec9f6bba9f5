"""``fsactors hil``: the simulated car in this process on the wall clock, on the car's transports
(see :mod:`fsactors.hil`); another process drives it with ``fsactors start --hardware car --car
configs/cars/hil.yaml``. Writes ``hil_report.json`` (the referee's laps and cones, the VCU's
emergency and whether it was a comms loss) to ``--out``."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Optional

import typer

DEFAULT_CHANNEL = "239.74.163.30"  # what configs/cars/hil.yaml names
DEFAULT_CAN_PORT = 43130
DEFAULT_GNSS_LINK = Path("/tmp/fsactors-hil/gnss")
DEFAULT_CAMERA = "zed2i_360p"
DEFAULT_CAMERA_PORT = 8764
DEFAULT_CONE_PORT = 43131


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


def hil(
    mission: str = typer.Option("skidpad", metavar="NAME",
                                help="the mission whose simulated car and referee run here"),
    track: Optional[str] = typer.Option(None, metavar="FILE|NAME",
                                        help="a track file, skidpad, acceleration or "
                                             "generated[:SEED]"),
    seed: int = typer.Option(0, min=0, metavar="N", help="seed of the sensors' noise"),
    out: Optional[Path] = typer.Option(None, metavar="DIR",
                                       help="where hil_report.json goes (default "
                                            "runs/hil-<timestamp>/)"),
    can_channel: str = typer.Option(DEFAULT_CHANNEL, metavar="GROUP",
                                    help="the CAN bus: udp_multicast IPv4 group on this host"),
    can_port: int = typer.Option(DEFAULT_CAN_PORT, min=1, max=65535, metavar="PORT",
                                 help="the CAN bus's UDP port"),
    gnss_link: Path = typer.Option(DEFAULT_GNSS_LINK, metavar="PATH",
                                   help="a stable link to the GNSS receiver's pty"),
    perception: str = typer.Option("vision", metavar="vision|model",
                                   help="vision: stream the camera (car file hil); model: "
                                        "send modelled cone observations over UDP instead "
                                        "(car file hil_model)"),
    cone_port: int = typer.Option(DEFAULT_CONE_PORT, min=1, max=65535, metavar="PORT",
                                  help="with --perception model: the UDP port on 127.0.0.1"),
    camera: str = typer.Option(DEFAULT_CAMERA, metavar="NAME",
                               help="with --perception vision: the stream's camera config "
                                    "(cameras/NAME.yaml: resolution, intrinsics)"),
    camera_port: int = typer.Option(DEFAULT_CAMERA_PORT, min=1, max=65535, metavar="PORT",
                                    help="the MJPEG stream's port on 127.0.0.1"),
    camera_fps: float = typer.Option(12.0, min=1.0, max=60.0, metavar="FPS",
                                     help="frames per second the stream is rendered at"),
    operator: str = typer.Option("script", metavar="script|keyboard",
                                 help="script: the mission's operator script (ASMS, TS, Go, "
                                      "RES); keyboard: type asms, ts, go or estop"),
    wait: float = typer.Option(600.0, min=1.0, metavar="SECONDS",
                               help="how long to wait for the AS on the bus"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress output"),
) -> None:
    """The simulator as the car, on the wall clock: VCU, RES and PCAN-GPS on a CAN bus, GNSS on
    a pty, the stereo camera as MJPEG over HTTP; hil_report.json at the end."""
    from fsactors.graph.loader import GraphRequest, build_graph, list_missions
    from fsactors.graph.spec import ConfigError

    if mission not in list_missions():
        _fail(f"--mission: {mission!r} is not one of {', '.join(list_missions())}")
    if perception not in ("vision", "model"):
        _fail(f"--perception: must be vision or model, not {perception!r}")
    if operator not in ("script", "keyboard"):
        _fail(f"--operator: must be script or keyboard, not {operator!r}")
    try:
        graph, _ = build_graph(GraphRequest(mission=mission, track=track))
    except ConfigError as e:
        _fail(e.problems[0])
    if perception == "vision":
        from fsactors.hw.stereo import load_camera_config

        try:
            load_camera_config(camera)
        except (ConfigError, ValueError, OSError) as e:
            _fail(f"--camera {camera}: {getattr(e, 'problems', [e])[0]}")
    out = out or Path("runs") / time.strftime("hil-%Y%m%d-%H%M%S")
    from fsactors.runtime.session import own_session

    own_session()  # the car's CPU share apart from the AS's (runtime/session.py)
    say = (lambda s: None) if quiet else (lambda s: typer.echo(s, err=True))
    report = run_hil(graph, seed=seed, out=out, can_channel=can_channel, can_port=can_port,
                     gnss_link=gnss_link, camera=camera if perception == "vision" else None,
                     cone_port=cone_port if perception == "model" else None,
                     camera_port=camera_port, camera_fps=camera_fps,
                     keyboard=operator == "keyboard", wait_s=wait, say=say)
    typer.echo(json.dumps({k: report[k] for k in (
        "mission", "final_vcu_state", "laps", "cones_hit", "emergency", "comms_loss",
        "end_reason")}, indent=1))
    raise typer.Exit(0 if report["expected"] else 1)


def run_hil(graph: Any, *, seed: int, out: Path, can_channel: str, can_port: int,
            gnss_link: Path, camera: str | None, camera_port: int, camera_fps: float,
            keyboard: bool, wait_s: float, say, cone_port: int | None = None) -> dict[str, Any]:
    """Open the transports, run the car until the run is over, close them (every process
    started here is ended by its PID); the report, also written to ``out/hil_report.json``."""
    from fsactors.graph.spec import RealtimeSpec
    from fsactors.hil.camera_stream import CameraStream, StreamConfig
    from fsactors.hil.car import HilCar, HilLimits, Operator, own_ids, world_for
    from fsactors.hw.canbus import open_bus
    from fsactors.hw.cone_link import ConeLinkSender
    from fsactors.missions import get_mission
    from fsactors.runtime.realtime import RealtimeThreads
    from fsactors.runtime.session import describe as describe_session
    from fsactors.sim.bridge import BusPort, SerialPort
    from fsactors.sim.world import OperatorScript

    ops = Operator() if keyboard else None
    script = OperatorScript(power_on_s=float("inf"), go_after_ready_s=float("inf")) \
        if keyboard else None
    world = world_for(graph, seed, operator=script, perception=cone_port is not None)
    mission = get_mission(graph.spec.mission)
    out.mkdir(parents=True, exist_ok=True)
    gnss_link.parent.mkdir(parents=True, exist_ok=True)
    stream = bus = serial = cones = None
    rt = RealtimeThreads(RealtimeSpec(policy="fifo", priority=60), "hil", warn=say)
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    cam_stats: dict[str, Any] = {}
    try:
        if camera is not None:  # first: its process must not inherit the loop's settings
            stream = CameraStream(StreamConfig(graph.params["sim"].track, graph.spec.mission,
                                               seed, camera, camera_fps, camera_port))
            say(f"hil: camera: {stream.start()} (pid {stream.pid})")
        if cone_port is not None:
            cones = ConeLinkSender(cone_port)
            say(f"hil: cones: modelled perception to udp 127.0.0.1:{cone_port}")
        bus = BusPort(open_bus("udp_multicast", can_channel, port=can_port, loopback=True),
                      own_ids())
        say(f"hil: CAN: udp_multicast {can_channel} port {can_port} (this host only)")
        serial = SerialPort(gnss_link)
        say(f"hil: GNSS: {serial.pty.slave_name} (linked at {gnss_link})")
        rt.lock_memory()
        car = HilCar(world, bus, serial, camera=stream, cones=cones, operator=ops,
                     limits=HilLimits(wait_s=wait_s, drive_s=graph.spec.max_sim_time_s),
                     realtime=rt, say=say, stop_event=stop)
        if keyboard:
            threading.Thread(target=_keyboard, args=(ops, stop, say), daemon=True,
                             name="hil-keyboard").start()
        report = car.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if cones is not None:
            cones.close()
        if serial is not None:
            serial.close()
        if bus is not None:
            bus.close()
        rt.close()
        if stream is not None:
            cam_stats = stream.stop()
    report["expected"] = (report["final_vcu_state"] == mission.expected_final.name.lower()
                          and (mission.laps == 0 or len(report["laps"]) >= mission.laps))
    report["seed"] = seed
    report["camera"] = cam_stats or None
    report["realtime"] = rt.report()
    report["session"] = describe_session()
    (out / "hil_report.json").write_text(json.dumps(report, indent=2))
    say(f"hil: {out / 'hil_report.json'}")
    return report


def _keyboard(ops, stop: threading.Event, say) -> None:
    """Operator commands from stdin, one a line."""
    say(f"hil: operator: type one of {', '.join(ops.COMMANDS)} and Enter")
    for line in sys.stdin:
        if stop.is_set():
            return
        if not ops.put(line.strip().lower()):
            say(f"hil: unknown command {line.strip()!r} (one of {', '.join(ops.COMMANDS)})")
