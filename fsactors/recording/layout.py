"""The Foxglove layout shipped for a run's topics (``foxglove_layout.json`` beside this module),
built with ``foxglove-sdk``'s typed layouts: a 3D view in the ``map`` frame (cone map,
boundaries, path, estimated and true car, the simulator's cone detections in ``base_link``),
the camera's left image, speed and yaw rate against time, and the AS state over time.

Regenerate the file after changing the layout: ``python -m fsactors.recording.layout``.
"""

from __future__ import annotations

import json
from pathlib import Path

import foxglove.layouts as fl

LAYOUT_FILE = Path(__file__).with_name("foxglove_layout.json")

SCENE_TOPICS = ("/mapper/map", "/mapper/boundaries", "/planner/path", "/ekf/state",
                "/sim/truth", "/sim/cones")
IMAGE_TOPIC = "/camera/frame"
PLOTS = ("/ekf/state/fields.v", "/sim/truth/fields.v", "/ekf/state/fields.yaw_rate")
AS_STATE = "/master/as_status.state"


def layout() -> fl.Layout:
    """The run's layout."""
    scene = fl.ThreeDeePanel(title="track", config=fl.ThreeDeeConfig(
        follow_tf="map", topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
                                 for t in SCENE_TOPICS}))
    image = fl.ImagePanel(title="camera (left)", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic=IMAGE_TOPIC)))
    plot = fl.PlotPanel(title="speed (m/s), yaw rate (rad/s)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=p) for p in PLOTS], show_legend=True))
    states = fl.StateTransitionsPanel(title="AS state", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=AS_STATE, label="AS")]))
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=image), fl.SplitItem(content=plot),
        fl.SplitItem(content=states, proportion=0.5)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=scene, proportion=2.0), fl.SplitItem(content=side)]))


def layout_json() -> str:
    """The layout as the JSON Foxglove imports (Layouts → Import from file), indented."""
    return json.dumps(json.loads(layout().to_json()), indent=1) + "\n"


if __name__ == "__main__":
    LAYOUT_FILE.write_text(layout_json())
    print(LAYOUT_FILE)
