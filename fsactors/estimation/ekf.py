"""Extended Kalman filter on the kinematic bicycle model (the paper's "Extended Kalman Filter").

State ``x = (x, y, yaw, v)``: base_link position in the map frame (local ENU, m), yaw CCW from +x
(east, rad) and speed (m/s). Inputs ``u = (a, δ)``: longitudinal acceleration (m/s²) and the
bicycle front-wheel steering angle (rad, + left).

Propagation over a step ``t`` (s). The paper measures heading from the y axis
(``x − t·v·sinθ, y + t·v·cosθ``); this project measures yaw CCW from +x, so::

    x   += t·v·cos(yaw)        y += t·v·sin(yaw)
    yaw += t·v·tan(δ)/l        v += t·a

and ``F`` is the true Jacobian of that map (the paper's printed A lacks the yaw-column terms
``−t·v·sin(yaw)`` and ``t·v·cos(yaw)``).

Measurements, each applied at its own stamp (``predict_to(t)`` then ``update_*``): GNSS x, y;
magnetometer yaw; speed ``v`` (median of the rear wheel speeds); IMU yaw rate
``ω = v·tan(δ)/l`` (nonlinear in the state and the current steering).

Noise defaults are the paper's: its Q is the per-step covariance at ``t_s = 0.1 s``
``diag(0.2², 0.2², (3°)², (0.5 km/h)²)``, here scaled by ``dt/0.1`` for other step lengths;
R is ``diag(0.2², 0.2², (10°)², (0.5 km/h)², (5°/60 per s)²)``.

No value can freeze or blow up the filter: the held inputs are clamped to physical ranges
(steering to the vehicle's limit, acceleration), speed and yaw-rate measurements past theirs
and samples with a non-finite stamp are rejected (counted ``invalid``), the speed state is
held within ``±v_max``, and a prediction never spans more than ``max_gap_s``: a longer gap
(every sensor silent, or a stamp far ahead) resets the filter, counted in ``resets`` with the
reason, and the next GNSS fix initialises it again. Measured on the simulated lap of
``tests/test_ekf.py`` (see ``bench/estimation.py``), the paper's 0.2 m position process noise
makes the filter copy every fix (no gain over raw RTK), so :meth:`EkfNoise.tuned` is what the
node uses by default; :meth:`EkfNoise.paper` keeps the printed values.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy import linalg
from scipy.stats import chi2

PAPER_STEP_S = 0.1
KMH = 1000.0 / 3600.0
SENSORS = ("gnss", "heading", "speed", "yaw_rate")


def wrap_angle(a):
    """Wrap an angle (rad, float or array) to [-π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class EkfNoise:
    """Process noise (1-sigma per 0.1 s step) and measurement noise (1-sigma) of the EKF."""

    q_pos: float = 0.2  # m per 0.1 s
    q_yaw: float = math.radians(3.0)  # rad per 0.1 s
    q_v: float = 0.5 * KMH  # m/s per 0.1 s
    r_pos: float = 0.2  # m, when a fix reports no accuracy
    r_yaw: float = math.radians(10.0)  # rad, when a heading reports no sigma
    r_v: float = 0.5 * KMH  # m/s
    r_yaw_rate: float = math.radians(5.0) / 60.0  # rad/s
    r_steer: float = math.radians(0.5)  # rad, steering input noise, folded into the ω update

    @classmethod
    def paper(cls) -> "EkfNoise":
        """The paper's Q and R, as printed."""
        return cls()

    @classmethod
    def tuned(cls) -> "EkfNoise":
        """Process noise for the kinematic model driven by measured steering and acceleration:
        position driven only through v and yaw (1 cm per step for unmodelled slip)."""
        return cls(q_pos=0.01, q_yaw=math.radians(0.3), q_v=0.05)


@dataclass
class EkfCounters:
    """Per-sensor counts: accepted updates, gated outliers, out-of-order and invalid samples."""

    accepted: Counter = field(default_factory=Counter)
    gated: Counter = field(default_factory=Counter)
    stale: Counter = field(default_factory=Counter)
    invalid: Counter = field(default_factory=Counter)


def _propagated(x: float, y: float, yaw: float, v: float, dt: float, accel: float,
                steer: float, wheelbase: float) -> tuple[float, float, float, float]:
    """The bicycle propagation of one state over ``dt`` s, on floats."""
    return (x + dt * v * math.cos(yaw), y + dt * v * math.sin(yaw),
            wrap_angle(yaw + dt * v * math.tan(steer) / wheelbase), v + dt * accel)


def _jacobian_terms(yaw: float, v: float, dt: float, steer: float,
                    wheelbase: float) -> tuple[float, float, float, float, float]:
    """The five entries of :func:`jacobian` that are not 0 or 1: ∂x/∂yaw, ∂x/∂v, ∂y/∂yaw,
    ∂y/∂v, ∂yaw/∂v."""
    return (-dt * v * math.sin(yaw), dt * math.cos(yaw), dt * v * math.cos(yaw),
            dt * math.sin(yaw), dt * math.tan(steer) / wheelbase)


def propagate(state: np.ndarray, dt: float, accel: float, steer: float,
              wheelbase: float) -> np.ndarray:
    """The bicycle propagation over ``dt`` s (yaw CCW from +x), yaw wrapped."""
    return np.array(_propagated(*map(float, state), dt, accel, steer, wheelbase))


def jacobian(state: np.ndarray, dt: float, steer: float, wheelbase: float) -> np.ndarray:
    """∂propagate/∂state, including the yaw column the paper's A omits."""
    a, b, c, d, e = _jacobian_terms(float(state[2]), float(state[3]), dt, steer, wheelbase)
    return np.array([[1.0, 0.0, a, b], [0.0, 1.0, c, d], [0.0, 0.0, 1.0, e],
                     [0.0, 0.0, 0.0, 1.0]])


Cov = tuple[tuple[float, float, float, float], ...]  # a symmetric 4x4 covariance, row by row


def _predicted_cov(P: Cov, a: float, b: float, c: float, d: float, e: float,
                   q: tuple[float, float, float, float]) -> Cov:
    """``F P Fᵀ + diag(q)`` for the bicycle Jacobian ``F`` of :func:`_jacobian_terms`, written
    out: ``F`` is the identity but for five entries, so the product is ~30 multiplications
    (upper triangle, mirrored: exactly symmetric)."""
    (p00, p01, p02, p03), (_, p11, p12, p13), (_, _, p22, p23), (_, _, _, p33) = P
    m00, m01 = p00 + a * p02 + b * p03, p01 + a * p12 + b * p13  # M = F P (the rows needed)
    m02, m03 = p02 + a * p22 + b * p23, p03 + a * p23 + b * p33
    m11, m12, m13 = p11 + c * p12 + d * p13, p12 + c * p22 + d * p23, p13 + c * p23 + d * p33
    m22, m23 = p22 + e * p23, p23 + e * p33
    n00, n01, n02 = m00 + a * m02 + b * m03 + q[0], m01 + c * m02 + d * m03, m02 + e * m03
    n11, n12, n22 = m11 + c * m12 + d * m13 + q[1], m12 + e * m13, m22 + e * m23 + q[2]
    return ((n00, n01, n02, m03), (n01, n11, n12, m13), (n02, n12, n22, m23),
            (m03, m13, m23, p33 + q[3]))


def _positive_definite(P: Cov) -> bool:
    """Whether the Cholesky factorisation of ``P`` succeeds (every pivot positive; NaN fails)."""
    (p00, p01, p02, p03), (_, p11, p12, p13), (_, _, p22, p23), (_, _, _, p33) = P
    if not p00 > 0.0:
        return False
    l00 = math.sqrt(p00)
    l10, l20, l30 = p01 / l00, p02 / l00, p03 / l00
    d1 = p11 - l10 * l10
    if not d1 > 0.0:
        return False
    l11 = math.sqrt(d1)
    l21, l31 = (p12 - l20 * l10) / l11, (p13 - l30 * l10) / l11
    d2 = p22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False
    l32 = (p23 - l30 * l20 - l31 * l21) / math.sqrt(d2)
    return p33 - l30 * l30 - l31 * l31 - l32 * l32 > 0.0


def _symmetric(P: np.ndarray) -> Cov:
    """A covariance array as :data:`Cov`, symmetrised."""
    return tuple(map(tuple, (0.5 * (P + P.T)).tolist()))


class _BicycleEkf(ExtendedKalmanFilter):
    """filterpy's EKF update for the 2-D GNSS fixes: filterpy's equations, operation for
    operation (so the same results to the last bit), without the copies it keeps for
    inspection (priors, posteriors, ``z``), which nothing here reads. The prediction and the
    scalar measurements are :class:`BicycleEkf`'s own, written out on floats (tested against
    filterpy's)."""

    def __init__(self):
        super().__init__(dim_x=4, dim_z=2)

    def update(self, z, HJacobian, Hx, R, residual=np.subtract):
        H = HJacobian(self.x)
        PHT = np.dot(self.P, H.T)
        self.S = np.dot(H, PHT) + R
        self.SI = linalg.inv(self.S)
        self.K = PHT.dot(self.SI)
        self.y = residual(z, Hx(self.x))
        self.x = self.x + np.dot(self.K, self.y)
        I_KH = self._I - np.dot(self.K, H)
        self.P = np.dot(I_KH, self.P).dot(I_KH.T) + np.dot(self.K, R).dot(self.K.T)


class BicycleEkf:
    """Multi-rate EKF of (x, y, yaw, v). Call ``predict_to(t)`` implicitly through the
    ``update_*`` methods (each takes the sample stamp, s); samples older than the filter time are
    rejected and counted. Angles and angle innovations are wrapped; updates outside the
    Mahalanobis gate (chi² probability ``gate_prob``) are rejected and counted per sensor, except
    that GNSS is re-accepted after ``gnss_regate_n`` consecutive rejections (filter divergence)."""

    def __init__(self, wheelbase: float = 1.53, wheel_radius: float = 0.2575,
                 noise: EkfNoise | None = None, gate_prob: float = 0.9999,
                 max_step_s: float = 0.02, dropout_after_s: float = 0.5,
                 gnss_regate_n: int = 10, p_floor: float = 1e-9,
                 steer_max: float = math.radians(30.0), accel_max: float = 20.0,
                 v_max: float = 50.0, yaw_rate_max: float = 10.0, max_gap_s: float = 5.0):
        self.noise = noise or EkfNoise.tuned()
        self.wheel_radius = wheel_radius
        # physical ranges: steering (rad) and acceleration (m/s²) inputs are clamped to them,
        # speed (m/s) and yaw-rate (rad/s) measurements past them rejected
        self.steer_max, self.accel_max = steer_max, accel_max
        self.v_max, self.yaw_rate_max = v_max, yaw_rate_max
        self.max_gap_s = max_gap_s  # s: the longest prediction; a longer gap resets
        self.resets = 0
        self.last_reset = ""
        self.max_step_s = max_step_s
        self.dropout_after_s = dropout_after_s
        self.gnss_regate_n = gnss_regate_n
        self.p_floor = p_floor
        self._gate = {m: chi2.ppf(gate_prob, m) for m in (1, 2)}
        self._wheelbase = wheelbase
        # the state (x, y, yaw, v) and its covariance on floats: a step's prediction and
        # scalar update are a few dozen float operations, far cheaper than numpy calls on 4x4
        self._x: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._P: Cov = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))
        self._gnss_kf = _BicycleEkf()  # the 2-D update's workspace
        self._q: dict[float, tuple[float, ...]] = {}  # Q's diagonal per prediction step dt (s)
        self.counters = EkfCounters()
        self.t: float | None = None  # filter time (s); None until initialised
        self.accel = 0.0  # m/s², held input
        self.steer = 0.0  # rad, held input
        self.last_gnss_t: float | None = None
        self.gnss_dropouts = 0  # gaps between accepted fixes longer than dropout_after_s
        self.max_gnss_gap_s = 0.0
        self._gnss_rejects = 0
        self._yaw_hint: float | None = None
        self._v_hint: float | None = None

    # --- state ---------------------------------------------------------------------------------

    @property
    def initialized(self) -> bool:
        return self.t is not None

    @property
    def x(self) -> np.ndarray:
        return np.array(self._x)

    @property
    def P(self) -> np.ndarray:
        return np.array(self._P)

    @property
    def wheelbase(self) -> float:
        return self._wheelbase

    @property
    def yaw_rate(self) -> float:
        """Model yaw rate v·tan(δ)/l (rad/s) at the current state and steering."""
        return self._x[3] * math.tan(self.steer) / self.wheelbase

    def gnss_age_s(self, now: float | None = None) -> float:
        """Seconds since the last accepted GNSS fix (inf before the first, or with no ``now``
        while the filter is not initialised)."""
        ref = self.t if now is None else now
        if self.last_gnss_t is None or ref is None:
            return math.inf
        return ref - self.last_gnss_t

    def dropout(self, now: float | None = None) -> bool:
        """True when no GNSS fix was accepted for ``dropout_after_s``."""
        return self.gnss_age_s(now) > self.dropout_after_s

    def initialize(self, t: float, x: float, y: float, yaw: float | None = None, v: float = 0.0,
                   pos_sigma: float = 0.1, yaw_sigma: float = math.radians(5.0),
                   v_sigma: float = 0.5) -> None:
        """Set the state at time ``t``; an unknown yaw gets a ±π prior."""
        if yaw is None:
            yaw, yaw_sigma = 0.0, math.pi
        self._x = (float(x), float(y), wrap_angle(float(yaw)), float(v))
        diag = (pos_sigma**2, pos_sigma**2, yaw_sigma**2, v_sigma**2)
        self._P = tuple(tuple(float(diag[i]) if i == j else 0.0 for j in range(4))
                        for i in range(4))
        self.t = float(t)

    def set_inputs(self, accel: float | None = None, steer: float | None = None) -> None:
        """Hold new inputs (m/s², rad) for the prediction, clamped to ``±accel_max`` and
        ``±steer_max``; NaN inputs are ignored."""
        if accel is not None and math.isfinite(accel):
            self.accel = min(max(float(accel), -self.accel_max), self.accel_max)
        if steer is not None and math.isfinite(steer):
            self.steer = min(max(float(steer), -self.steer_max), self.steer_max)

    def reset(self, why: str) -> None:
        """Forget the state (counted in ``resets``, ``why`` kept): the next GNSS fix
        initialises the filter again."""
        self.t = None
        self._yaw_hint = self._v_hint = None
        self.resets += 1
        self.last_reset = why

    def predict_to(self, t: float) -> bool:
        """Propagate to time ``t`` (s) in steps of at most ``max_step_s``. False, and nothing
        changes, if ``t`` is not finite or older than the filter time; False after a
        :meth:`reset` if ``t`` is more than ``max_gap_s`` ahead."""
        if not math.isfinite(t):
            return False
        if self.t is None:
            return True
        if t < self.t:
            return False
        if t - self.t > self.max_gap_s:
            self.reset(f"prediction of {t - self.t:.3g} s > max_gap_s {self.max_gap_s:g} s")
            return False
        n, l, accel, steer = self.noise, self._wheelbase, self.accel, self.steer
        x, P = self._x, self._P
        while t - self.t > 1e-12:
            dt = min(self.max_step_s, t - self.t)
            q = self._q.get(dt)
            if q is None:
                q = tuple(v * (dt / PAPER_STEP_S)
                          for v in (n.q_pos**2, n.q_pos**2, n.q_yaw**2, n.q_v**2))
                self._q[dt] = q
            # F at the state before the step; F P Fᵀ + Q stays PD
            P = _predicted_cov(P, *_jacobian_terms(x[2], x[3], dt, steer, l), q)
            x = _propagated(*x, dt, accel, steer, l)
            self.t += dt
        self.t = float(t)
        if not -self.v_max <= x[3] <= self.v_max:
            x = (*x[:3], min(max(x[3], -self.v_max), self.v_max))
        self._x, self._P = x, P
        return True

    def predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance propagated to ``t`` (at most ``max_gap_s`` ahead) without
        changing the filter."""
        saved = (self._x, self._P, self.t, self.resets, self.last_reset)  # (immutable)
        try:
            if self.t is not None and math.isfinite(t):
                self.predict_to(min(max(t, self.t), self.t + self.max_gap_s))
            return np.array(self._x), np.array(self._P)
        finally:
            self._x, self._P, self.t, self.resets, self.last_reset = saved

    # --- measurements --------------------------------------------------------------------------

    def update_gnss(self, t: float, east: float, north: float, h_acc: float | None = None) -> bool:
        """GNSS position in the map frame (m); ``h_acc`` (1-sigma horizontal accuracy, m) sets R.
        The first valid fix initialises the filter."""
        if not (math.isfinite(t) and math.isfinite(east) and math.isfinite(north)):
            self.counters.invalid["gnss"] += 1
            return False
        given = h_acc is not None and math.isfinite(h_acc) and h_acc > 0
        sigma = h_acc if given else self.noise.r_pos
        if self.t is not None and t - self.t > self.max_gap_s:
            self.predict_to(t)  # resets: this fix starts the filter again
        if self.t is None:
            v_known = self._v_hint is not None
            self.initialize(t, east, north, self._yaw_hint, self._v_hint or 0.0, pos_sigma=sigma,
                            yaw_sigma=self.noise.r_yaw, v_sigma=1.0 if v_known else 10.0)
            self.last_gnss_t = float(t)
            self.counters.accepted["gnss"] += 1
            return True
        gated_before = self.counters.gated["gnss"]
        ok = self._update_position(t, east, north, sigma**2,
                                   force=self._gnss_rejects >= self.gnss_regate_n)
        if ok:
            self._gnss_accepted(t)
            self._gnss_rejects = 0
        elif self.counters.gated["gnss"] > gated_before:
            self._gnss_rejects += 1
        return ok

    def _gnss_accepted(self, t: float) -> None:
        """Book a fix accepted at ``t`` (s): a gap since the last one over ``dropout_after_s``
        was a dropout."""
        gap = t - self.last_gnss_t if self.last_gnss_t is not None else 0.0
        self.max_gnss_gap_s = max(self.max_gnss_gap_s, gap)
        if gap > self.dropout_after_s:
            self.gnss_dropouts += 1
        self.last_gnss_t = float(t)

    def update_heading(self, t: float, yaw: float, sigma: float | None = None) -> bool:
        """Magnetometer yaw in the map frame (rad, CCW from east) with its 1-sigma."""
        if not (math.isfinite(t) and math.isfinite(yaw)):
            self.counters.invalid["heading"] += 1
            return False
        if self.t is None:
            self._yaw_hint = float(yaw)
            return True
        s = sigma if sigma is not None and math.isfinite(sigma) and sigma > 0 else self.noise.r_yaw
        return self._update_scalar("heading", t, float(yaw), 2, 1.0, s * s, angle=True)

    def update_wheels(self, t: float, rl_rpm: float, rr_rpm: float,
                      steer: float | None = None) -> bool:
        """Speed from the rear wheels: median of the rear wheel speeds (rpm) times the wheel radius
        (for two wheels, their mean). ``steer`` (rad) becomes the held steering input."""
        v = (float(rl_rpm) + float(rr_rpm)) / 2 * 2 * math.pi / 60 * self.wheel_radius
        if not (math.isfinite(t) and -self.v_max <= v <= self.v_max):  # NaN fails too
            self.counters.invalid["speed"] += 1
            return False
        if self.t is None:
            self._v_hint = v
            self.set_inputs(steer=steer)
            return True
        if t < self.t:
            self.counters.stale["speed"] += 1
            return False
        if not self.predict_to(t):
            return False
        self.set_inputs(steer=steer)
        return self._update_scalar("speed", t, v, 3, 1.0, self.noise.r_v**2)

    def update_yaw_rate(self, t: float, omega: float) -> bool:
        """IMU yaw rate (rad/s) against ``h(x) = v·tan(δ)/l`` with the held steering δ; R adds
        the steering noise propagated through h."""
        if not (math.isfinite(t) and -self.yaw_rate_max <= omega <= self.yaw_rate_max):
            self.counters.invalid["yaw_rate"] += 1
            return False
        if self.t is None:
            return True
        l, d = self.wheelbase, self.steer
        k = math.tan(d) / l
        v = self._x[3]
        r = self.noise.r_yaw_rate**2 + (v / (l * math.cos(d) ** 2) * self.noise.r_steer) ** 2
        return self._update_scalar("yaw_rate", t, float(omega), 3, k, r)

    # --- machinery -----------------------------------------------------------------------------

    def _update_position(self, t: float, east: float, north: float, r: float,
                         force: bool) -> bool:
        """The GNSS fix (map frame, m; variance ``r`` m² per axis): ``H = [I₂ 0]``, gated on
        its Mahalanobis distance, then filterpy's update."""
        if t < self.t:
            self.counters.stale["gnss"] += 1
            return False
        if not self.predict_to(t):  # a gap past max_gap_s: the filter was reset
            return False
        x, P = self._x, self._P
        y0, y1 = east - x[0], north - x[1]
        s00, s01, s11 = P[0][0] + r, P[0][1], P[1][1] + r
        det = s00 * s11 - s01 * s01
        d2 = (s11 * y0 * y0 - 2.0 * s01 * y0 * y1 + s00 * y1 * y1) / det if det > 0 else math.nan
        if not self._gated("gnss", d2, 2, force):
            return False
        kf, H = self._gnss_kf, np.eye(2, 4)
        kf.x, kf.P = np.array(x), np.array(P)
        kf.update(np.array([east, north]), lambda _x: H, lambda s: s[:2], R=np.eye(2) * r)
        self._x, self._P = tuple(kf.x.tolist()), _symmetric(kf.P)
        self._accept("gnss")
        return True

    def _update_scalar(self, sensor: str, t: float, z: float, j: int, c: float, r: float,
                       angle: bool = False, force: bool = False) -> bool:
        """A scalar measurement ``z = c·x[j]`` (variance ``r``) at ``t`` s: filterpy's equations
        (gain, Joseph-form covariance ``(I−khᵀ) P (I−khᵀ)ᵀ + r kkᵀ``) written out for
        ``h = c·e_j``, S computed once for the gate and the gain. The IMU's 400 Hz yaw rate
        comes this way."""
        if t < self.t:
            self.counters.stale[sensor] += 1
            return False
        if not self.predict_to(t):  # a gap past max_gap_s: the filter was reset
            return False
        x, P = self._x, self._P
        y = z - x[j] * c
        if angle:
            y = wrap_angle(y)
        q0, q1, q2, q3 = P[j]  # row j = column j
        qj = P[j][j]
        s = c * c * qj + r
        if not self._gated(sensor, y * y / s, 1, force):
            return False
        k0, k1, k2, k3 = c * q0 / s, c * q1 / s, c * q2 / s, c * q3 / s
        g0, g1, g2, g3 = c * k0, c * k1, c * k2, c * k3  # (I − khᵀ) = I − g e_jᵀ
        a0, a1, a2, a3 = q0 - g0 * qj, q1 - g1 * qj, q2 - g2 * qj, q3 - g3 * qj  # its P's col j
        (p00, p01, p02, p03), (_, p11, p12, p13), (_, _, p22, p23), (_, _, _, p33) = P
        n00 = p00 - g0 * q0 - a0 * g0 + r * k0 * k0
        n01 = p01 - g0 * q1 - a0 * g1 + r * k0 * k1
        n02 = p02 - g0 * q2 - a0 * g2 + r * k0 * k2
        n03 = p03 - g0 * q3 - a0 * g3 + r * k0 * k3
        n11 = p11 - g1 * q1 - a1 * g1 + r * k1 * k1
        n12 = p12 - g1 * q2 - a1 * g2 + r * k1 * k2
        n13 = p13 - g1 * q3 - a1 * g3 + r * k1 * k3
        n22 = p22 - g2 * q2 - a2 * g2 + r * k2 * k2
        n23 = p23 - g2 * q3 - a2 * g3 + r * k2 * k3
        n33 = p33 - g3 * q3 - a3 * g3 + r * k3 * k3
        self._x = (x[0] + k0 * y, x[1] + k1 * y, x[2] + k2 * y, x[3] + k3 * y)
        self._P = ((n00, n01, n02, n03), (n01, n11, n12, n13), (n02, n12, n22, n23),
                   (n03, n13, n23, n33))
        self._accept(sensor)
        return True

    def _gated(self, sensor: str, d2: float, dim: int, force: bool) -> bool:
        """False (counted) if the Mahalanobis distance² ``d2`` is not finite or, unless
        ``force``, outside the gate."""
        if not math.isfinite(d2):
            self.counters.invalid[sensor] += 1
            return False
        if d2 > self._gate[dim] and not force:
            self.counters.gated[sensor] += 1
            return False
        return True

    def _accept(self, sensor: str) -> None:
        x = self._x
        self._x = (x[0], x[1], wrap_angle(x[2]), x[3])
        self._condition()
        self.counters.accepted[sensor] += 1

    def _condition(self) -> None:
        """Keep P positive definite (P is symmetric by construction): an eigenvalue floor
        where its Cholesky factorisation fails."""
        if not _positive_definite(self._P):
            w, V = np.linalg.eigh(np.array(self._P))
            self._P = _symmetric((V * np.maximum(w, self.p_floor)) @ V.T)

    def health(self, now: float | None = None) -> dict:
        """Counters and GNSS status, JSON-able."""
        c = self.counters
        return {
            "gated": {s: c.gated[s] for s in SENSORS},
            "stale": {s: c.stale[s] for s in SENSORS},
            "invalid": {s: c.invalid[s] for s in SENSORS},
            "gnss_age_s": round(age, 3) if math.isfinite(age := self.gnss_age_s(now)) else None,
            "dropout": self.dropout(now),
            "gnss_dropouts": self.gnss_dropouts,
            "max_gnss_gap_s": round(self.max_gnss_gap_s, 3),
            "resets": self.resets,
            "last_reset": self.last_reset,
        }
