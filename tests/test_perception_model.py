"""Modelled cone perception against the paper's depth-error study: median range error 0.5 m at
7 m, underestimation, blue nearer than yellow around 3 m, FOV and range limits, detection falling
with distance, colour confusion, occlusion and covariance consistency."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsactors.messages import ConeColor
from fsactors.sim.perception_model import ConePerceptionModel, PerceptionParams

CAM = (0.75, 0.0)
PERFECT_DETECTION = {"detect_prob_near": 1.0, "detect_range_50_m": 1000.0, "p_unknown": 0.0,
                     "p_swap": 0.0}


def model(cones_xy, colors, seed=0, **kw) -> ConePerceptionModel:
    return ConePerceptionModel(PerceptionParams(**kw), np.asarray(cones_xy, float),
                               np.asarray(colors), np.random.default_rng(seed))


def ranges_of(m: ConePerceptionModel, n: int, pose=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Estimated camera ranges of a single-cone scene over n frames (NaN when not seen)."""
    out = np.full(n, np.nan)
    for i in range(n):
        obs = m.observe(*pose, stamp=i / 30)
        if len(obs.xy):
            out[i] = np.hypot(*(obs.xy[0] - CAM))
    return out


def test_median_range_error_at_7m_is_half_a_metre_and_mostly_short():
    m = model([[CAM[0] + 7.0, 0.0]], [ConeColor.YELLOW], **PERFECT_DETECTION)
    err = ranges_of(m, 4000) - 7.0
    assert np.isfinite(err).all()
    assert np.median(np.abs(err)) == pytest.approx(0.5, abs=0.03)
    assert np.mean(err < 0) == pytest.approx(0.8, abs=0.03)  # underestimates range
    assert np.mean(err) < -0.35


def test_range_error_grows_roughly_exponentially_with_distance():
    med = []
    for d in (2.0, 5.0, 8.0, 11.0):
        m = model([[CAM[0] + d, 0.0]], [ConeColor.YELLOW], seed=int(d), **PERFECT_DETECTION)
        med.append(np.median(np.abs(ranges_of(m, 1500) - d)))
    med = np.array(med)
    assert med[0] < 0.15 and med[-1] > 1.0
    ratios = med[1:] / med[:-1]  # equal steps in d → roughly constant growth factor > 1
    assert (ratios > 1.5).all() and ratios.max() / ratios.min() < 1.8


def test_blue_cones_are_placed_nearer_than_yellow_around_3m():
    far = {}
    for color in (ConeColor.BLUE, ConeColor.YELLOW):
        m = model([[CAM[0] + 3.0, 0.0]], [color], seed=5, **PERFECT_DETECTION)
        far[color] = ranges_of(m, 1500)
    diff = np.mean(far[ConeColor.YELLOW]) - np.mean(far[ConeColor.BLUE])
    assert diff == pytest.approx(0.15, abs=0.02)  # the blue-only extra shortening at its peak
    at_7 = [np.mean(ranges_of(model([[CAM[0] + 7.0, 0.0]], [c], seed=6, **PERFECT_DETECTION),
                              1500)) for c in (ConeColor.BLUE, ConeColor.YELLOW)]
    assert abs(at_7[0] - at_7[1]) < 0.08  # the colour effect is a medium-range one


def test_field_of_view_and_range_limits():
    ang = np.radians(np.arange(-177.5, 180, 5.0))  # no cone exactly on the FOV edge
    ring = CAM + 8.0 * np.column_stack([np.cos(ang), np.sin(ang)])
    beyond = np.array([[CAM[0] + 15.5, 0.0], [CAM[0] + 0.3, 0.0]])  # too far, too near
    m = model(np.vstack([ring, beyond]), [ConeColor.BLUE] * (len(ring) + 2),
              bearing_noise_deg=0.0, **PERFECT_DETECTION)
    idx, _, brg = m.visible(0.0, 0.0, 0.0)
    assert np.abs(brg).max() <= math.radians(60.0)
    assert sorted(idx.tolist()) == np.flatnonzero(np.abs(ang) <= math.radians(60.0)).tolist()
    obs = m.observe(0.0, 0.0, 0.0, stamp=0.0)
    bearing = np.arctan2(obs.xy[:, 1] - CAM[1], obs.xy[:, 0] - CAM[0])
    assert len(obs.xy) == 24 and np.abs(bearing).max() <= math.radians(60.0) + 1e-9
    # the same scene seen from a car turned 90° left and moved: FOV follows the pose
    idx2, _, _ = m.visible(CAM[0], -CAM[0], math.pi / 2)  # camera at the ring centre
    assert sorted(idx2.tolist()) == np.flatnonzero(
        np.abs(np.remainder(ang - math.pi / 2 + math.pi, 2 * math.pi) - math.pi)
        <= math.radians(60.0)).tolist()


def test_detection_rate_falls_with_distance():
    rates = []
    for d in (3.0, 9.0, 12.0, 14.5):
        m = model([[CAM[0] + d, 0.0]], [ConeColor.YELLOW], seed=int(d))
        seen = np.isfinite(ranges_of(m, 2000))
        rates.append(seen.mean())
        assert seen.mean() == pytest.approx(float(m.detect_prob(d)), abs=0.035)
    assert rates[0] > 0.95 and rates[2] == pytest.approx(0.49, abs=0.04) and rates[3] < 0.2
    assert all(a > b for a, b in zip(rates, rates[1:]))


def test_colour_confusion_rates():
    m = model([[CAM[0] + 4.0, 0.0]], [ConeColor.BLUE],
              **{**PERFECT_DETECTION, "p_unknown": 0.05, "p_swap": 0.02})
    colors = np.concatenate([m.observe(0, 0, 0, i / 30).color for i in range(6000)])
    assert len(colors) == 6000
    assert np.mean(colors == ConeColor.UNKNOWN) == pytest.approx(0.05, abs=0.01)
    assert np.mean(colors == ConeColor.YELLOW) == pytest.approx(0.02, abs=0.006)
    assert np.mean(colors == ConeColor.BLUE) == pytest.approx(0.93, abs=0.012)


def test_occlusion_hides_a_cone_right_behind_another():
    cones = [[CAM[0] + 4.0, 0.0], [CAM[0] + 8.0, 0.05], [CAM[0] + 8.0, 1.0]]
    colors = [ConeColor.YELLOW, ConeColor.BLUE, ConeColor.ORANGE]
    idx, _, _ = model(cones, colors).visible(0.0, 0.0, 0.0)
    assert idx.tolist() == [0, 2]  # the blue one is behind the yellow one
    idx, _, _ = model(cones, colors, occlusion=False).visible(0.0, 0.0, 0.0)
    assert idx.tolist() == [0, 1, 2]


def test_covariance_is_consistent_with_the_error_and_in_base_link():
    rng = np.random.default_rng(4)
    r = rng.uniform(2.0, 12.0, 40)
    b = rng.uniform(-1.0, 1.0, 40)
    truth = CAM + np.column_stack([r * np.cos(b), r * np.sin(b)])
    colors = rng.integers(0, 2, 40)
    m = model(truth, colors, seed=1, occlusion=False, **PERFECT_DETECTION)
    order = m.visible(0.0, 0.0, 0.0)[0]  # observations come nearest first
    nees, n = 0.0, 0
    for i in range(600):
        obs = m.observe(0.0, 0.0, 0.0, stamp=i / 30)
        assert len(obs.xy) == 40 and obs.cov.shape == (40, 2, 2)
        e = obs.xy - truth[order]  # identity pose: base_link = map
        nees += np.einsum("ni,nij,nj->", e, np.linalg.inv(obs.cov), e)
        n += len(e)
    assert nees / n == pytest.approx(2.0, rel=0.05)  # E[eᵀ C⁻¹ e] = dim for a 2nd-moment C
    # the long axis of each covariance points along the ray from the camera
    w, v = np.linalg.eigh(obs.cov)
    major = v[:, :, 1]
    ray = (truth[order] - CAM) / r[order, None]
    assert np.abs(np.einsum("ni,ni->n", major, ray)).min() > 0.99


def test_observations_are_in_base_link():
    cone = np.array([[10.0, 5.0]])
    m = model(cone, [ConeColor.YELLOW], median_abs_error_at_7m_m=1e-4, bearing_noise_deg=0.0,
              **PERFECT_DETECTION)
    obs = m.observe(8.0, 2.0, math.pi / 2, stamp=1.0)  # car at (8, 2) facing north
    assert obs.xy[0] == pytest.approx([3.0, -2.0], abs=1e-3)  # 3 m ahead, 2 m to the right
    assert obs.stamp == 1.0 and obs.trace == (("camera", 1.0),)


def test_same_seed_same_frames():
    cones = np.array([[5.0, 1.0], [9.0, -1.5], [12.0, 2.0]])
    a = model(cones, [0, 1, 2], seed=3).observe(0.0, 0.0, 0.1, 0.0)
    b = model(cones, [0, 1, 2], seed=3).observe(0.0, 0.0, 0.1, 0.0)
    assert np.array_equal(a.xy, b.xy) and np.array_equal(a.color, b.color)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="NaN"):
        model([[1.0, float("nan")]], [0])
    with pytest.raises(ValueError, match="rows"):
        model([[1.0, 2.0]], [0, 1])
    with pytest.raises(ValueError, match="ConeColor"):
        model([[1.0, 2.0]], [9])
    with pytest.raises(ValueError, match="non-finite"):
        model([[1.0, 2.0]], [0]).observe(float("nan"), 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        PerceptionParams(fov_deg=0.0)
