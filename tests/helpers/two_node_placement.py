"""Run a small graph on a two-node ray.cluster_utils.Cluster (own process: it needs its own Ray)
and print the placement as JSON."""

import json
import os
import shutil
import tempfile
import textwrap
from pathlib import Path

tmp = tempfile.mkdtemp(prefix="fsa-2node-")
os.environ["RAY_TMPDIR"] = tmp
os.environ["RAY_AUTH_TOKEN_PATH"] = str(Path(tmp) / "auth_token")

from fsactors.runtime.ray_host import FAST_HEALTH, prepare_ray_env  # noqa: E402

prepare_ray_env(tmp)

import ray  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

from fsactors.graph.validate import validate_graph  # noqa: E402
from fsactors.graph.yaml_io import load_merged  # noqa: E402
from fsactors.runtime.runs import run_graph  # noqa: E402

cluster = Cluster(initialize_head=True, head_node_args={
    "num_cpus": 1, "resources": {"onboard": 1}, "node_ip_address": "127.0.0.1",
    "include_dashboard": False, "_system_config": FAST_HEALTH})
incar = cluster.add_node(num_cpus=1, resources={"incar": 1}, node_ip_address="127.0.0.1")
try:
    ray.init(address=cluster.address, namespace="fsa-2node", log_to_driver=False)
    cluster.wait_for_nodes()
    g_path = Path(tmp) / "g.yaml"
    g_path.write_text(textwrap.dedent("""
    groups:
      gateway: {resources: {incar: 1}}
    nodes:
      src: {kind: source, group: core}
      gw: {kind: relay, group: gateway, inputs: {in: src/out}}
      back: {kind: sink, group: core, inputs: {in: gw/out}}
    """))
    data, origin = load_merged(g_path)
    g = validate_graph(data, g_path.resolve(), origin)
    res = run_graph(g, data, sim_time_s=0.3, record=("back/seen",))
    head_id = [n["NodeID"] for n in ray.nodes() if n["Resources"].get("onboard")][0]
    print(json.dumps({"placement": res.placement, "incar_node": incar.node_id,
                      "onboard_node": head_id, "count": res.counts.get("back/seen", 0)}))
finally:
    ray.shutdown()
    cluster.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)
