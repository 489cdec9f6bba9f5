"""Which track a run uses: a rule layout, a seeded generated circuit, or a file."""

from __future__ import annotations

from pathlib import Path

from fsactors.sim import tracks
from fsactors.sim.track_formats import load_track
from fsactors.sim.tracks import Track

DEFAULT_TRACK = {
    "acceleration": "acceleration",
    "skidpad": "skidpad",
    "autocross": "generated",
    "trackdrive": "generated",
    "ebs_test": "acceleration",
    "inspection": "acceleration",
}


def resolve_track(spec: str, mission: str, seed: int = 0) -> Track:
    """``spec``: ``skidpad`` | ``acceleration`` (FS rule layouts), ``generated`` or
    ``generated:SEED`` (a seeded circuit for autocross/trackdrive), ``default`` (the mission's
    usual track), or a path to a track file (EUFS CSV, FSSIM or PacSim YAML)."""
    if spec in ("", "default"):
        spec = DEFAULT_TRACK[mission]
    if spec == "skidpad":
        return tracks.skidpad()
    if spec == "acceleration":
        return tracks.acceleration()
    if spec == "generated" or spec.startswith("generated:"):
        track_seed = int(spec.partition(":")[2] or seed)
        kind = mission if mission in ("autocross", "trackdrive") else "trackdrive"
        return tracks.generate(track_seed, kind)
    p = Path(spec)
    if not p.is_file():
        raise FileNotFoundError(f"track file not found: {spec}")
    kind = mission if mission in ("skidpad", "acceleration", "autocross", "trackdrive") else None
    return load_track(p, kind=kind)
