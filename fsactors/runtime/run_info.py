"""What every host of a run needs to know (:class:`RunInfo`), and the names of the hosts that
are not a group of nodes."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from typing import Any

from fsactors import dataplane as dp
from fsactors.runtime.faults import Fault

DRIVER = "_driver"
HB_PREFIX = "_hb:"  # pseudo-node publishing a host's heartbeats


@dataclass
class RunInfo:
    """What every host of a run needs to know."""

    run_id: str
    ipc_dir: str
    clock: str = "lockstep"
    step_s: float = 0.01
    seed: int = 0
    mission: str = ""
    run_dir: str | None = None
    faults: tuple[Fault, ...] = ()
    record: tuple[str, ...] | str = ()  # topics sent to the driver; "all" for every topic
    # the hosts record their outputs and heartbeats to MCAP for the driver's Recorder (the
    # camera frames go to the driver, which records them: mcap_records.recorded_by_driver)
    record_mcap: bool = False
    record_first_id: int = 0  # this host's first MCAP id (set by the driver per incarnation)
    heartbeats_to_driver: bool = False  # the driver shows them (dashboard); always with "all"
    record_period_s: float = 0.1  # run-clock s between a recording host's batches of records
    done_every: int = 4  # lockstep: steps a host reports done together (driver.Driver.window)
    # lockstep on Ray: "groups", one host per group; "loop", the groups of each cycle of the
    # graph in one host where they fit on one Ray node (fsactors.runtime.layout)
    lockstep_hosts: str = "groups"
    transport: str = field(default_factory=dp.default_transport)  # a name in dp.transports()
    # TCP between hosts on different machines ("machines", set by the driver for a cluster
    # that spans more than one), between every two ("all": FSACTORS_DATAPLANE_TCP=all, to try
    # the car's two-computer data plane on one machine) or never ("")
    tcp: str = field(default_factory=lambda: os.environ.get("FSACTORS_DATAPLANE_TCP", ""))
    token: str = field(default_factory=lambda: secrets.token_hex(16))  # TCP connections show it
    trace: bool = False  # send a digest of every message with the steps done
    wall_t0: float = 0.0  # time.time() at run start (wall mode)
    heartbeat_period_s: float = 0.02  # wall mode
    driver_heartbeat_period_s: float = 0.1  # heartbeats for the driver (recording, dashboard)
    replay: str | None = None  # recording whose outputs stand in for the ``replayed`` nodes
    replayed: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)
    # "module:function"s each host calls with itself once configured, to attach its hooks
    # (fsactors.runtime.hooks), e.g. a benchmark's probe: FSACTORS_HOST_HOOKS, comma-separated
    host_hooks: tuple[str, ...] = field(default_factory=lambda: tuple(
        filter(None, os.environ.get("FSACTORS_HOST_HOOKS", "").split(","))))
