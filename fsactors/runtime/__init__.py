"""fsactors.runtime: the hosting of a graph's nodes (on Ray or in one process), its clocks and
supervision.

Ray reads ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` once, when it is first imported, and with
clusters on it turns 127.0.0.1 into the machine's routable address and its servers listen on
every interface. It is set here, before any module of this package can import Ray, so one
machine keeps Ray on loopback; :func:`fsactors.runtime.ray_host.init_ray` applies the same
choice again for a program that imported Ray before this package. ``FSACTORS_RAY_CLUSTER=1``
(a run across computers) leaves clusters on.
"""

import os

if os.environ.get("FSACTORS_RAY_CLUSTER") != "1":
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
