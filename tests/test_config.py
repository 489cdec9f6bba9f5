"""Graph validation: every kind of configuration error is caught before anything starts."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fsactors.graph.loader import GraphRequest, build_graph, list_missions
from fsactors.graph.spec import ConfigError
from fsactors.graph.validate import load_graph


def write(tmp_path: Path, text: str, name: str = "g.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


GOOD = """
nodes:
  src: {kind: source, params: {rate_hz: 50}}
  relay: {kind: relay, inputs: {in: src/out}}
  sink: {kind: sink, inputs: {in: {from: relay/out, policy: queue, depth: 4}}}
"""


def problems(tmp_path: Path, text: str) -> list[str]:
    with pytest.raises(ConfigError) as e:
        load_graph(write(tmp_path, text))
    return e.value.problems


def test_good_graph_orders_nodes(tmp_path):
    g = load_graph(write(tmp_path, GOOD))
    assert g.order == ["src", "relay", "sink"]
    assert g.spec.nodes["sink"].inputs["in"].policy == "queue"
    assert g.params["src"].rate_hz == 50


@pytest.mark.parametrize(
    "text, expected",
    [
        ("nodes: {a: {kind: nosuch}}", "unknown node kind 'nosuch'"),
        ("nodes: {s: {kind: source}, r: {kind: relay, inputs: {in: s/out, bogus: s/out}}}",
         "field 'inputs.bogus': unknown input"),
        ("nodes: {r: {kind: relay, inputs: {in: ghost/out}}}", "dangling input: no node 'ghost'"),
        ("nodes: {s: {kind: source}, r: {kind: relay, inputs: {in: s/nope}}}", "has no output 'nope'"),
        ("nodes: {s: {kind: source, params: {rate_hz: -5}}}", "field 'params.rate_hz'"),
        ("nodes: {s: {kind: source, params: {rate: 5}}}", "field 'params.rate'"),
        ("nodes: {s: {kind: source, colour: red}}", "field 'colour'"),
        ("nodez: {}", "field 'nodez'"),
        ("nodes: {r: {kind: relay}}", "field 'inputs.in': required input not wired"),
        ("nodes: {s: {kind: source}, r: {kind: relay, inputs: {in: {from: s/out, policy: lifo}}}}",
         "field 'inputs.in.policy'"),
        ("nodes: {s: {kind: source}, r: {kind: relay, inputs: {in: justname}}}", "must be 'node/output'"),
        ("nodes: {a: {kind: relay, inputs: {in: b/out}}, b: {kind: relay, inputs: {in: a/out}}}",
         "cycle without a feedback edge"),
        ("nodes:\n  s: {kind: source}\n  s: {kind: sink}\n", "duplicate key 's'"),
        ("nodes: {s: {kind: source}}\ngroups: {lonely: {resources: {incar: 1}}}", "no node is placed"),
    ],
)
def test_each_error_is_reported(tmp_path, text, expected):
    found = problems(tmp_path, text)
    assert any(expected in p for p in found), found
    assert all(str(tmp_path / "g.yaml") in p for p in found), found


def test_type_mismatch(tmp_path):
    text = """
    nodes:
      s: {kind: source}
      k: {kind: sink, inputs: {in: s/out}}
      m: {kind: merge, inputs: {a: k/seen}}
    """
    load_graph(write(tmp_path, text))  # ControlCommand -> ControlCommand is fine
    text_bad = """
    nodes:
      gw: {kind: source}
      k: {kind: sink, inputs: {in: gw/out}}
      m: {kind: master, inputs: {vcu: k/seen, health: k/seen}}
    """
    found = problems(tmp_path, text_bad)
    assert any("type mismatch" in p and "ControlCommand" in p for p in found), found


def test_many_problems_reported_at_once(tmp_path):
    found = problems(tmp_path, "nodes: {a: {kind: nosuch}, b: {kind: source, params: {rate_hz: 0}}}")
    assert len(found) == 2


def test_extends_merges_and_removes(tmp_path):
    write(tmp_path, GOOD + "  extra: {kind: sink, inputs: {in: src/out}}\n", "base.yaml")
    child = write(tmp_path, """
    extends: base.yaml
    mission: demo
    nodes:
      src: {params: {rate_hz: 20}}
      extra: null
    """, "child.yaml")
    g = load_graph(child)
    assert g.spec.mission == "demo"
    assert g.params["src"].rate_hz == 20
    assert "extra" not in g.spec.nodes and "sink" in g.spec.nodes


def test_error_names_the_file_that_defined_the_node(tmp_path):
    write(tmp_path, "nodes: {s: {kind: source}}\n", "base.yaml")
    child = write(tmp_path, "extends: base.yaml\nnodes: {r: {kind: relay, inputs: {in: s/gone}}}\n", "child.yaml")
    with pytest.raises(ConfigError) as e:
        load_graph(child)
    assert "child.yaml: node 'r'" in str(e.value)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_graph(tmp_path / "none.yaml")
    with pytest.raises(ConfigError, match="line"):
        load_graph(write(tmp_path, "nodes: {a: [unclosed\n"))


def test_every_mission_file_validates():
    missions = list_missions()
    assert {"acceleration", "skidpad", "autocross", "trackdrive", "ebs_test", "inspection"} <= set(missions)
    for m in missions:
        build_graph(GraphRequest(mission=m))


def test_cli_validate_exit_codes(tmp_path):
    bad = write(tmp_path, "nodes: {a: {kind: nosuch}, b: {kind: source, params: {rate_hz: 0}}}")
    r = subprocess.run([sys.executable, "-m", "fsactors.cli", "validate", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 2 and all("g.yaml" in ln for ln in lines), r.stderr
    good = write(tmp_path, GOOD, "ok.yaml")
    r = subprocess.run([sys.executable, "-m", "fsactors.cli", "validate", str(good)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
