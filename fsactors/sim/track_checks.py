"""Whether a loaded track can carry a mission: the geometry a loader accepts but a run cannot use
(all cones at one spot, most cones listed twice, a circuit that crosses itself, an open layout for
a lapped mission, closed for a straight one, too few timekeeping gates). Positions in map-frame
metres."""

from __future__ import annotations

import numpy as np

from fsactors.sim.referee import LAPS, Referee
from fsactors.sim.tracks import Track, polyline_self_intersects
from fsactors.sim.world import REFEREE_MISSION

# FS rules: a track is at least 3 m wide, so cones spanning less hold no car between them
MIN_EXTENT_M = 3.0
# the loader drops a cone listed twice (a loop's closing cone); a file listing more than this
# share of its cones twice is a broken export, not a closed loop
DUPLICATE_SHARE_MAX = 0.5
CLOSED_MISSIONS = frozenset({"autocross", "trackdrive"})
OPEN_MISSIONS = frozenset({"acceleration", "skidpad", "ebs_test"})


def track_problems(track: Track, mission: str | None) -> list[str]:
    """What makes ``track`` unusable for ``mission`` (None: as a layout, for no mission in
    particular): one phrase per problem, empty if none."""
    cones = np.asarray(track.cones_xy, float).reshape(-1, 2)
    if len(cones) == 0:
        return ["no cones"]
    problems: list[str] = []
    extent = float(np.hypot(*np.ptp(cones, axis=0)))
    if extent < MIN_EXTENT_M:
        return [f"degenerate layout: all {len(cones)} cones lie within {extent:.2f} m "
                f"(a track spans at least {MIN_EXTENT_M:g} m)"]
    twice = int(track.meta.get("duplicate_cones", 0))
    if twice > DUPLICATE_SHARE_MAX * len(cones):
        problems.append(f"{twice} of the file's {twice + len(cones)} cones are listed twice "
                        "(more than a loop's closing cone)")
    if track.closed:
        for what, line in (("centre line", track.centerline), ("left boundary", track.left),
                           ("right boundary", track.right)):
            if len(line) >= 4 and polyline_self_intersects(np.asarray(line, float), closed=True):
                problems.append(f"the closed circuit crosses itself (its {what} self-intersects)")
                break
    if mission in CLOSED_MISSIONS and not track.closed:
        problems.append(f"{mission} needs a closed circuit, this layout is open")
    elif mission in OPEN_MISSIONS and track.closed:
        problems.append(f"{mission} needs an open layout, this one is a closed circuit")
    referee_mission = REFEREE_MISSION.get(mission, mission) if mission else None
    if not problems and referee_mission in LAPS:
        try:  # the simulator's own judge: the gates it times and the line it measures against
            Referee(track, referee_mission)
        except ValueError as e:
            problems.append(str(e))
    return problems
