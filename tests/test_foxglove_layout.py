"""The Foxglove layout shipped for a run's topics: the package's file is the one the layout code
builds, and every topic it shows is one a run records, of the kind its panel draws."""

from __future__ import annotations

import json

from fsactors import messages as m
from fsactors.graph.loader import GraphRequest, build_graph
from fsactors.recording import foxglove as fx
from fsactors.recording import layout


def _outputs(**req) -> dict[str, type]:
    graph, _ = build_graph(GraphRequest(mission="skidpad", **req))
    return {f"/{n}/{port}": cls for n in graph.order
            for port, cls in graph.node_class(n).outputs.items() if isinstance(cls, type)}


def test_the_shipped_layout_is_the_built_one():
    assert layout.LAYOUT_FILE.read_text() == layout.layout_json()
    doc = json.loads(layout.LAYOUT_FILE.read_text())
    panels = [item["content"] for item in doc["content"]["items"]]
    assert panels[0]["panelType"] == "ThreeDee"
    assert set(panels[0]["config"]["topics"]) == set(layout.SCENE_TOPICS)


def test_the_layouts_topics_are_recorded_with_the_schemas_its_panels_draw():
    model, vision = _outputs(), _outputs(perception="vision")
    scene = (m.ConeMap, m.ConeObservations, m.TrackBoundaries, m.Path, m.VehicleState,
             m.VehicleTruth)
    for topic in layout.SCENE_TOPICS:  # SceneUpdates: the converters of these types
        assert model[topic] in scene and model[topic] in fx.CONVERTERS, topic
    assert vision[layout.IMAGE_TOPIC] is m.StereoFrame  # a CompressedImage
    for path in layout.PLOTS:  # fields of the /fields channels of the states
        topic, field = path.split(".")
        cls = model[topic.removesuffix("/fields")]
        assert topic.endswith("/fields") and field in cls.__dataclass_fields__, path
    topic, field = layout.AS_STATE.split(".")
    assert model[topic] is m.AsStatus and field in m.AsStatus.__dataclass_fields__
