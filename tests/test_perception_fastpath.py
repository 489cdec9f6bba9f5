"""The modelled perception's per-cone Python path against the numpy formulation it replaced
(tests/helpers/perception_reference.py, kept verbatim): on every track kind, seen from the
driving line and from anywhere around it, with the default and with extreme parameters, every
frame must be the same to the bit and the random stream must stay in step."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fsactors.messages import digest
from fsactors.sim.perception_model import ConePerceptionModel, PerceptionParams
from fsactors.sim.tracks import acceleration, generate, skidpad, transform

sys.path.insert(0, str(Path(__file__).parent / "helpers"))
from perception_reference import ReferencePerceptionModel  # noqa: E402

TRACKS = {
    "skidpad": skidpad,
    "acceleration": acceleration,
    "circuit": lambda: generate(7),
    "circuit_moved": lambda: transform(generate(3), -300.0, 120.0, -2.0),
}
PARAMS = {
    "default": {},
    "wide_far_no_occlusion": {"fov_deg": 360.0, "range_max_m": 60.0, "occlusion": False},
    "near_narrow_big_cones": {"fov_deg": 40.0, "range_min_m": 2.0, "range_max_m": 6.0,
                              "cone_radius_m": 0.6},
    "noisy_confused": {"bearing_noise_deg": 5.0, "median_abs_error_at_7m_m": 3.0,
                       "p_unknown": 0.3, "p_swap": 0.3, "detect_prob_near": 0.5},
}


def poses(track, seed: int, n: int):
    """Base_link poses (x, y, yaw): half along the centre line with noise, half anywhere in
    the track's bounding box with any heading."""
    rng = np.random.default_rng(seed)
    line = track.centerline
    lo, hi = track.cones_xy.min(axis=0) - 5.0, track.cones_xy.max(axis=0) + 5.0
    for k in range(n):
        if k % 2:
            x, y = rng.uniform(lo, hi)
            yield float(x), float(y), float(rng.uniform(-math.pi, math.pi))
        else:
            i = int(rng.integers(len(line) - 1))
            (x0, y0), (x1, y1) = line[i], line[i + 1]
            yield (float(x0 + rng.normal(0, 0.8)), float(y0 + rng.normal(0, 0.8)),
                   math.atan2(y1 - y0, x1 - x0) + float(rng.normal(0, 0.3)))


@pytest.mark.parametrize("params", sorted(PARAMS))
@pytest.mark.parametrize("name", sorted(TRACKS))
def test_frames_match_the_numpy_formulation_bit_for_bit(name, params):
    track = TRACKS[name]()
    p = PerceptionParams(**PARAMS[params])
    fast = ConePerceptionModel(p, track.cones_xy, track.cones_color, np.random.default_rng(4))
    ref = ReferencePerceptionModel(p, track.cones_xy, track.cones_color, np.random.default_rng(4))
    seen = 0
    for k, (x, y, yaw) in enumerate(poses(track, 1, 200)):
        a, b = fast.observe(x, y, yaw, k / 30), ref.observe(x, y, yaw, k / 30)
        assert digest(a) == digest(b), (name, params, k)
        seen += len(a.xy)
        va, vb = fast.visible(x, y, yaw), ref.visible(x, y, yaw)
        assert all(u.dtype == v.dtype and np.array_equal(u, v) for u, v in zip(va, vb))
    assert seen > 40  # not vacuous: the frames hold cones
    assert fast.rng.random() == ref.rng.random()  # the streams are still in step


def test_ties_in_range_keep_the_index_order_and_occlusion_of_hidden_cones_counts():
    """Cones at the same range come in index order; a cone hidden behind a nearer one still
    hides the one behind it (as in the numpy formulation)."""
    ring = 6.0 * np.column_stack([np.cos(np.linspace(-0.9, 0.9, 9)),
                                  np.sin(np.linspace(-0.9, 0.9, 9))])
    row = np.array([[3.0, 0.0], [5.0, 0.01], [7.0, 0.02], [9.0, -0.01]])
    cones = np.vstack([ring[::-1], row]) + [0.75, 0.0]
    colors = np.arange(len(cones)) % 4
    p = PerceptionParams(cone_radius_m=0.3)
    fast = ConePerceptionModel(p, cones, colors, np.random.default_rng(0))
    ref = ReferencePerceptionModel(p, cones, colors, np.random.default_rng(0))
    idx, d, _ = fast.visible(0.0, 0.0, 0.0)
    assert idx.tolist() == ref.visible(0.0, 0.0, 0.0)[0].tolist()
    assert 9 in idx and not {10, 11, 12} & set(idx.tolist())
    assert np.all(np.diff(d) >= 0)
    for k in range(50):
        assert digest(fast.observe(0.0, 0.0, 0.0, k)) == digest(ref.observe(0.0, 0.0, 0.0, k))


def test_an_empty_view_is_an_empty_frame():
    cones = np.array([[100.0, 0.0], [-50.0, 3.0]])
    m = ConePerceptionModel(PerceptionParams(), cones, [0, 1], np.random.default_rng(0))
    obs = m.observe(0.0, 0.0, 0.0, 0.5)
    assert obs.xy.shape == (0, 2) and obs.cov.shape == (0, 2, 2) and obs.color.shape == (0,)
    assert obs.color.dtype == np.int64 and obs.xy.dtype == float
    none = ConePerceptionModel(PerceptionParams(), np.zeros((0, 2)), [], np.random.default_rng(0))
    assert len(none.observe(0.0, 0.0, 0.0, 0.5).xy) == 0
