"""``fsactors cluster``: bring up the car's two computers as one Ray cluster. ``head`` on the
on-board computer, ``join`` on the in-car PC, each with its resources (the graph's placement
names), on one interface (loopback unless named), with Ray's token; ``status`` lists the
nodes, where each resource's task lands and each node's clock; ``stop`` ends what ``head`` or
``join`` started, by PID. Bad input is one line on stderr and exit status 2."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from fsactors.app.help_format import PlainCommand

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                  short_help="This computer's node of the car's Ray cluster.",
                  help="Start, inspect and stop this computer's node of the car's Ray cluster.")

DIR_OPTION = typer.Option(None, "--dir", metavar="DIR", file_okay=False,
                          help="the node's state folder (default /tmp/fsa-cluster-<uid>)")
ADDRESS_OPTION = typer.Option("127.0.0.1", "--address", metavar="IP",
                              help="this computer's address the other computer reaches "
                                   "(default 127.0.0.1: this machine only)")
CPUS_OPTION = typer.Option(None, "--num-cpus", min=0, metavar="N",
                           help="CPUs this node offers Ray (default: all)")
STORE_OPTION = typer.Option(None, "--object-store-mb", min=50, metavar="MB",
                            help="Ray's object store on this node (default: Ray's)")


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


def _dir(state_dir: Optional[Path]) -> Path:
    from fsactors.runtime.cluster_node import default_dir

    return state_dir or default_dir()


def _started(state) -> None:
    from fsactors.runtime.cluster_node import driver_command

    res = ", ".join(f"{k}={v:g}" for k, v in state.resources.items())
    typer.echo(f"{state.role} node up on {state.node_ip} ({res}); cluster {state.address}")
    if state.role == "head":
        typer.echo(f"join:  copy {state.token_file} to the other computer, then there: fsactors "
                   f"cluster join {state.address} --token-file FILE --address ITS_IP")
    typer.echo(f"run:   {driver_command(state)}")


@app.command(cls=PlainCommand, short_help="Start the cluster's head node here.")
def head(
    address: str = ADDRESS_OPTION,
    port: int = typer.Option(6379, min=1, max=65535, metavar="PORT",
                             help="the port the other computer and drivers join (default "
                                  "6379, Ray's)"),
    resources: str = typer.Option("onboard", metavar="NAMES",
                                  help="this computer's resources: onboard, incar, "
                                       "NAME=COUNT,... or JSON (default onboard)"),
    token_file: Optional[Path] = typer.Option(
        None, "--token-file", metavar="FILE", dir_okay=False,
        help="the cluster token (default DIR/auth_token, made if missing)"),
    num_cpus: Optional[int] = CPUS_OPTION,
    object_store_mb: Optional[int] = STORE_OPTION,
    state_dir: Optional[Path] = DIR_OPTION,
) -> None:
    """Start the head node (Ray's GCS) with this computer's resources."""
    from fsactors.runtime.cluster_node import (TOKEN_FILE, ClusterError, check_head_port,
                                               check_node_ip, ensure_token, parse_resources,
                                               start_node)
    from fsactors.runtime.ray_host import FAST_HEALTH

    d = _dir(state_dir)
    try:
        ip = check_node_ip(address)
        res = parse_resources(resources)
        check_head_port(port)
        token = ensure_token(token_file or d / TOKEN_FILE)
        state = start_node(d, ip, res, token, head_port=port, num_cpus=num_cpus,
                           object_store_mb=object_store_mb, system_config=FAST_HEALTH)
    except (ClusterError, OSError) as e:
        _fail(str(e))
    _started(state)


@app.command(cls=PlainCommand, short_help="Join the cluster at HEAD with this computer.")
def join(
    head_address: str = typer.Argument(..., metavar="HEAD", help="the head's IP:PORT"),
    address: str = ADDRESS_OPTION,
    resources: str = typer.Option("incar", metavar="NAMES",
                                  help="this computer's resources (default incar: the CAN "
                                       "gateway's)"),
    token_file: Path = typer.Option(..., "--token-file", metavar="FILE", exists=True,
                                    dir_okay=False,
                                    help="the head's token file, copied to this computer"),
    num_cpus: Optional[int] = CPUS_OPTION,
    object_store_mb: Optional[int] = STORE_OPTION,
    state_dir: Optional[Path] = DIR_OPTION,
) -> None:
    """Start a node that joins the head with this computer's resources."""
    from fsactors.runtime.cluster_node import (ClusterError, check_node_ip, host_port,
                                               parse_resources, start_node)

    try:
        host, port = host_port(head_address)
        ip = check_node_ip(address)
        res = parse_resources(resources)
        if not token_file.read_text().strip():
            raise ClusterError(f"--token-file: {token_file} is empty")
        state = start_node(_dir(state_dir), ip, res, token_file.resolve(),
                           join=f"{host}:{port}", num_cpus=num_cpus,
                           object_store_mb=object_store_mb)
    except (ClusterError, OSError) as e:
        _fail(str(e))
    _started(state)


@app.command(cls=PlainCommand, short_help="The cluster's nodes, placement and clocks.")
def status(
    state_dir: Optional[Path] = DIR_OPTION,
    as_json: bool = typer.Option(False, "--json", help="print it as JSON"),
) -> None:
    """List the cluster's nodes with their resources, the node a task asking for each resource
    runs on, and each node's clock offset against this computer's."""
    from fsactors.runtime.clock_check import DEFAULT_BOUND_MS
    from fsactors.runtime.cluster_node import ClusterError, cluster_report, read_state

    d = _dir(state_dir)
    try:
        state = read_state(d)
        if state is None:
            raise ClusterError(f"--dir {d}: no node was started there")
        rep = cluster_report(state)
    except ClusterError as e:
        _fail(str(e))
    rep["this_node"] = {"role": state.role, "node_ip": state.node_ip, "dir": str(d)}
    if as_json:
        typer.echo(json.dumps(rep, indent=1))
        return
    typer.echo(f"cluster {rep['address']}: {len(rep['nodes'])} node(s)")
    for nid, n in rep["nodes"].items():
        res = ", ".join(f"{k}={v:g}" for k, v in sorted(n.get("resources", {}).items())
                        if k not in ("memory", "object_store_memory"))
        c = n.get("clock")
        clock = (f"clock {c['offset_ms']:+.3f} ms (rtt {c['rtt_ms']:.3f} ms)"
                 + ("  OFF" if abs(c["offset_ms"]) > DEFAULT_BOUND_MS else "")) if c \
            else f"clock not read: {n.get('error', 'no answer')}"
        typer.echo(f"  {nid[:8]} {n.get('ip', '?'):<15} {res}  {clock}")
    for k, nid in rep["placement"].items():
        typer.echo(f"  {k}: task ran on {nid[:8] if nid else 'NO NODE (pending)'}")


@app.command(cls=PlainCommand, short_help="Stop the node this computer started.")
def stop(state_dir: Optional[Path] = DIR_OPTION) -> None:
    """End the processes of the node started from --dir, by PID (never 'ray stop')."""
    from fsactors.runtime.cluster_node import ClusterError, stop_node

    try:
        ended = stop_node(_dir(state_dir))
    except ClusterError as e:
        _fail(str(e))
    typer.echo(f"stopped: {len(ended)} process(es) ended")
