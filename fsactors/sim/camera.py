"""Synthetic stereo camera: renders FS cones on textured ground under a sky, for both rectified
eyes, with ground-truth boxes.

Geometry. Cones stand on the ground plane z = 0 of base_link (x fwd, y left, z up; rear-axle
centre). The left camera sits at a :class:`~fsactors.hw.stereo.CameraMount` (position, pitch +
down); the right eye is ``baseline_m`` to its right, so the pair is rectified and a point at
depth z has disparity ``fx·B/z``. Camera frame: OpenCV (x right, y down, z forward). Images are
pinhole-exact (no lens distortion): the rectified images a stereo camera delivers.

Cones are frusta, drawn band by band (colour, stripes) as the convex hull of the projected band
rims, so they are perspective-correct from any height and pitch; far-to-near painting handles
occlusion. The ground texture is anchored to the map frame (``car_pose_map``), so it moves
consistently with the car and both eyes see the same texture (stereo matches on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fsactors.hw.stereo import CameraMount, StereoCalibration, load_calibration
from fsactors.messages import ConeColor

# BGR colours
_BLUE, _YELLOW, _ORANGE = (190, 75, 15), (0, 205, 250), (0, 105, 250)
_WHITE, _BLACK, _GREY = (235, 235, 235), (30, 30, 30), (140, 140, 140)


@dataclass(frozen=True)
class ConeModel:
    """Cone geometry (m): body frustum radii at the bottom/top, height, square base plate side,
    and colour bands as (from, to) height fractions with a BGR colour."""

    height: float
    r_base: float
    r_top: float
    plate: float
    bands: tuple[tuple[float, float, tuple[int, int, int]], ...]


def _striped(body, stripe, cuts):
    edges = (0.0, *cuts, 1.0)
    pairs = zip(edges, edges[1:])
    return tuple((a, b, stripe if i % 2 else body) for i, (a, b) in enumerate(pairs))


# FS cones: small 228x228x325 mm, large 285x285x505 mm (FS Handbook / FSG competition handbook).
CONE_MODELS: dict[int, ConeModel] = {
    ConeColor.BLUE: ConeModel(0.325, 0.095, 0.022, 0.228, _striped(_BLUE, _WHITE, (0.42, 0.62))),
    ConeColor.YELLOW: ConeModel(0.325, 0.095, 0.022, 0.228,
                                _striped(_YELLOW, _BLACK, (0.42, 0.62))),
    ConeColor.ORANGE: ConeModel(0.325, 0.095, 0.022, 0.228,
                                _striped(_ORANGE, _WHITE, (0.33, 0.47, 0.6, 0.74))),
    ConeColor.LARGE_ORANGE: ConeModel(0.505, 0.125, 0.025, 0.285,
                                      _striped(_ORANGE, _WHITE, (0.4, 0.52, 0.64, 0.76))),
    ConeColor.UNKNOWN: ConeModel(0.325, 0.095, 0.022, 0.228, ((0.0, 1.0, _GREY),)),
}
_PLATE_H = 0.02  # base plate thickness (m)
_RIM_PTS = 12  # samples per band rim
_CONE_SHADE_SD = 0.06  # per-cone brightness spread (dirt, orientation to the sun)
_GROUND_MAX_M = 150.0  # ground rays are cut here (the texture has faded to its mean by then)


class RenderParams(BaseModel):
    """Renderer settings: image effects, culling and ground-truth filters."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_range_m: float = Field(40.0, gt=0.0)  # cones farther away are not drawn
    noise_sigma: float = Field(2.0, ge=0.0, le=30.0)  # per-pixel Gaussian noise (grey levels)
    blur_sigma_px: float = Field(0.6, ge=0.0, le=5.0)  # Gaussian blur (optics, focus)
    motion_blur_px: int = Field(0, ge=0, le=31)  # horizontal motion-blur kernel length
    lighting_jitter: float = Field(0.25, ge=0.0, le=0.8)  # ± relative brightness per scene
    backgrounds: int = Field(12, ge=0, le=200)  # background objects (boards, tents, trees)
    texture_m_per_px: float = Field(0.02, gt=0.0)  # ground texture resolution
    ground_fade_m: float = Field(25.0, gt=0.0)  # ground texture contrast e-folding distance
    min_box_px: float = Field(4.0, ge=0.0)  # GT boxes smaller (height) are dropped
    min_visible_frac: float = Field(0.3, ge=0.0, le=1.0)  # GT of mostly occluded cones dropped
    antialias: bool = True


@dataclass(frozen=True)
class RenderTruth:
    """Ground truth of one rendered left image: boxes (N,4: x1,y1,x2,y2 px), classes (N,)
    ConeColor, cone positions in base_link (N,2 m), horizontal range from the left camera (N, m),
    optical-axis depth of the cone's lower half (N, m) and visible fraction (N,)."""

    boxes: np.ndarray
    classes: np.ndarray
    xy_base: np.ndarray
    range_m: np.ndarray
    depth_m: np.ndarray
    visible: np.ndarray


def camera_pose(mount: CameraMount, baseline_m: float, eye: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (rows: camera x right, y down, z forward, in base_link) and position (base_link,
    m) of the left (eye 0) or right (eye 1) camera."""
    c, s = math.cos(mount.pitch), math.sin(mount.pitch)
    rot = np.array([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])
    pos = np.array([mount.x, mount.y, mount.z]) + eye * baseline_m * rot[0]
    return rot, pos


def _tileable_noise(rng: np.random.Generator, n: int, scale_px: float) -> np.ndarray:
    """Periodic (tileable) smooth noise n x n, zero mean, unit std, features ~``scale_px``."""
    spec = np.fft.fft2(rng.standard_normal((n, n)))
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n)))
    spec *= np.exp(-(f * scale_px) ** 2)
    out = np.fft.ifft2(spec).real
    return ((out - out.mean()) / (out.std() + 1e-12)).astype(np.float32)


class StereoRenderer:
    """Renders rectified stereo pairs of cones for one calibration; ``rng`` drives the scene
    (lighting, textures, backgrounds, noise), so a seed gives the same images."""

    def __init__(self, calib: StereoCalibration, rng: np.random.Generator,
                 mount: CameraMount | None = None, params: RenderParams | None = None,
                 scene_centre: tuple[float, float] = (0.0, 0.0), scene_radius_m: float = 60.0):
        if calib.needs_rectification:
            raise ValueError("the renderer draws rectified images: calibration must have no "
                             "distortion or rectification")
        self.calib = calib
        self.rng = rng
        self.mount = mount or CameraMount()
        self.params = params or RenderParams()
        self._ground_cache: tuple[CameraMount, dict[int, tuple]] | None = None  # last mount only
        n, pad = 512, 32
        self._tex_fine = _tileable_noise(rng, n, 3.0)
        self._tex_coarse = _tileable_noise(rng, n, 25.0)
        self._flat_ground = np.empty((calib.height, calib.width, 3), np.uint8)
        self._noise = [np.rint(rng.standard_normal((calib.height + pad, calib.width + pad, 3),
                                                   dtype=np.float32) * self.params.noise_sigma)
                       .astype(np.int16) for _ in range(2)] if self.params.noise_sigma > 0 else None
        self._local = {k: self._cone_points(m) for k, m in CONE_MODELS.items()}
        self._local_all = {k: np.vstack(v) for k, v in self._local.items()}
        self._part_colours = {  # plate (darker than the body), then the bands
            k: np.array([[v * 0.7 for v in m.bands[0][2]]] + [b[2] for b in m.bands])
            for k, m in CONE_MODELS.items()}
        self.randomize_scene(scene_centre, scene_radius_m)

    # --- scene ---------------------------------------------------------------------------------

    def randomize_scene(self, centre: tuple[float, float] = (0.0, 0.0),
                        radius_m: float = 60.0) -> None:
        """Draw new lighting, sky, ground colour and texture mix, and background objects (placed
        in the map frame on a ring of ``radius_m`` around ``centre``)."""
        rng, p, c = self.rng, self.params, self.calib
        self.gain = 1.0 + p.lighting_jitter * rng.uniform(-1.0, 1.0)
        self.tint = rng.uniform(0.92, 1.08, 3)
        self.sky_top = self._light(rng.uniform([180, 110, 40], [245, 185, 120]))
        self.sky_horizon = self._light(rng.uniform([200, 195, 185], [250, 245, 240]))
        # asphalt, grass, concrete
        base = rng.choice([[95, 95, 100], [80, 110, 85], [130, 130, 128]])
        mean = self._light(base + rng.uniform(-10, 10, 3))
        contrast = cv2.addWeighted(self._tex_fine, rng.uniform(8.0, 18.0) * self.gain,
                                   self._tex_coarse, rng.uniform(4.0, 14.0) * self.gain, 0.0)
        self.ground_texture = cv2.merge([np.clip(contrast + m, 0, 255).astype(np.uint8)
                                         for m in mean])
        self._tex_offset = rng.uniform(0, self.ground_texture.shape[0], 2)
        self._flat_ground[:] = mean.astype(np.uint8)
        t = np.linspace(0.0, 1.0, c.height)[:, None]  # sky gradient, reaching horizon colour at cy
        t = np.clip(t * c.height / max(c.cy, 1.0), 0.0, 1.0)
        self._sky = np.clip(self.sky_top * (1 - t) + self.sky_horizon * t, 0, 255).astype(np.uint8)
        self.backgrounds = self._sample_backgrounds(centre, radius_m)

    def _light(self, bgr) -> np.ndarray:
        return np.clip(np.asarray(bgr, float) * self.gain * self.tint, 0, 255)

    def _sample_backgrounds(self, centre, radius_m) -> list[tuple[np.ndarray, tuple]]:
        """Vertical quads (4,3 map frame) facing the centre, with a colour."""
        out = []
        for _ in range(self.params.backgrounds):
            a = self.rng.uniform(0, 2 * math.pi)
            r = radius_m * self.rng.uniform(0.6, 1.4)
            mid = np.array(centre) + r * np.array([math.cos(a), math.sin(a)])
            tangent = np.array([-math.sin(a), math.cos(a)])
            w, h, z0 = self.rng.uniform(2.0, 10.0), self.rng.uniform(1.0, 6.0), 0.0
            p0, p1 = mid - 0.5 * w * tangent, mid + 0.5 * w * tangent
            quad = np.array([[*p0, z0], [*p1, z0], [*p1, z0 + h], [*p0, z0 + h]])
            out.append((quad, tuple(float(v) for v in self._light(self.rng.uniform(20, 230, 3)))))
        return out

    @staticmethod
    def _cone_points(m: ConeModel) -> list[np.ndarray]:
        """Local points (base centre at origin, z up) of each convex part: plate, then bands."""
        ang = np.linspace(0, 2 * math.pi, _RIM_PTS, endpoint=False)
        ring = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
        h = m.plate / 2
        sq = np.array([[h, h, 0], [h, -h, 0], [-h, -h, 0], [-h, h, 0]], float)
        parts = [np.vstack([sq, sq + [0, 0, _PLATE_H]])]
        for f0, f1, _ in m.bands:
            rings = []
            for f in (f0, f1):
                r = m.r_base + (m.r_top - m.r_base) * f
                rings.append(ring * r + [0, 0, _PLATE_H + f * (m.height - _PLATE_H)])
            parts.append(np.vstack(rings))
        return parts

    # --- projection ----------------------------------------------------------------------------

    def project(self, points_base: np.ndarray, eye: int = 0,
                mount: CameraMount | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (...,2: u, v) and depths (..., m along the optical axis) of base_link points."""
        rot, pos = camera_pose(mount or self.mount, self.calib.baseline_m, eye)
        cam = (np.asarray(points_base, float) - pos) @ rot.T
        z = cam[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.calib.fx * cam[..., 0] / z + self.calib.cx,
                           self.calib.fy * cam[..., 1] / z + self.calib.cy], axis=-1)
        return uv, z

    def _ground_map(self, mount: CameraMount, eye: int) -> tuple:
        """First ground row, base_link ground point (x, y; float32 HxWx2) of each pixel below the
        horizon, and the texture-contrast weight by distance (and 1 - weight), for one eye."""
        if self._ground_cache is None or self._ground_cache[0] != mount:
            self._ground_cache = (mount, {})
        cache = self._ground_cache[1]
        if eye in cache:
            return cache[eye]
        c = self.calib
        rot, pos = camera_pose(mount, c.baseline_m, eye)
        # horizon: rays with zero vertical component; ground rows lie below it
        v_h = c.cy - c.fy * math.tan(mount.pitch)
        row0 = int(np.clip(math.floor(v_h) + 1, 0, c.height))
        u, v = np.meshgrid(np.arange(c.width, dtype=np.float32),
                           np.arange(row0, c.height, dtype=np.float32))
        rays = np.stack([(u - c.cx) / c.fx, (v - c.cy) / c.fy, np.ones_like(u)], axis=-1) \
            @ rot.astype(np.float32)
        with np.errstate(divide="ignore"):
            s = np.where(rays[..., 2] < -1e-9, -pos[2] / rays[..., 2], _GROUND_MAX_M)
        s = np.minimum(s, _GROUND_MAX_M)  # farther ground is flat colour anyway
        gxy = np.stack([pos[0] + s * rays[..., 0], pos[1] + s * rays[..., 1]], -1)
        w = np.exp(-s / self.params.ground_fade_m).astype(np.float32)
        cache[eye] = (row0, gxy.astype(np.float32), w, 1.0 - w)
        return cache[eye]

    # --- rendering -----------------------------------------------------------------------------

    def render(
        self,
        cones_xy_base: np.ndarray,
        cones_color: np.ndarray,
        *,
        mount: CameraMount | None = None,
        car_pose_map: tuple[float, float, float] = (0.0, 0.0, 0.0),
        stereo: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None, RenderTruth]:
        """Render (left, right, truth) for cones at ``cones_xy_base`` (N,2, base_link, m) with
        ``cones_color`` (N,) ConeColor. ``car_pose_map`` (x, y, yaw) places the ground texture and
        background objects (map frame); ``mount`` overrides the renderer's camera mount;
        ``stereo=False`` renders the left image only (right is None)."""
        xy = np.asarray(cones_xy_base, float).reshape(-1, 2)
        colors = np.asarray(cones_color, np.int64).reshape(-1)
        if len(xy) != len(colors):
            raise ValueError(f"{len(xy)} cone positions but {len(colors)} colours")
        finite = np.isfinite(xy).all(axis=1)
        xy, colors = xy[finite], colors[finite]
        colors = np.where(np.isin(colors, list(CONE_MODELS)), colors, int(ConeColor.UNKNOWN))
        mount = mount or self.mount
        c, p = self.calib, self.params
        shade = np.clip(1.0 + _CONE_SHADE_SD * self.rng.standard_normal(len(xy)), 0.7, 1.2)
        cx, cy, cyaw = car_pose_map
        cos_y, sin_y = math.cos(cyaw), math.sin(cyaw)

        # ground point (base_link) -> texture pixel: rotate/translate into the map frame, scale;
        # the translation is wrapped to one texture period to keep remap's coordinates small
        n, k = self.ground_texture.shape[0], 1.0 / p.texture_m_per_px
        to_tex = k * np.array([[cos_y, -sin_y, 0.0], [sin_y, cos_y, 0.0]])
        to_tex[:, 2] = np.mod(np.array([cx, cy]) * k + self._tex_offset, n)
        images, id_map, polys_left = [], None, None
        for eye in (0, 1) if stereo else (0,):
            row0, gxy, w, w1 = self._ground_map(mount, eye)
            img = np.empty((c.height, c.width, 3), np.uint8)
            img[:row0] = self._sky[:row0, None]
            ground = cv2.remap(self.ground_texture, cv2.transform(gxy, to_tex), None,
                               cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            img[row0:] = cv2.blendLinear(ground, self._flat_ground[row0:], w, w1)
            polys = self._scene_polygons(xy, colors, shade, mount, eye, car_pose_map)
            if eye == 0:
                id_map = np.zeros((c.height, c.width), np.int32)
                polys_left = polys
            line = cv2.LINE_AA if p.antialias else cv2.LINE_8
            for _, cone_idx, pts_list in polys:
                for pts, colour in pts_list:
                    ipts = np.rint(pts * 16).astype(np.int32)
                    cv2.fillConvexPoly(img, ipts, colour, line, shift=4)
                    if eye == 0:
                        cv2.fillConvexPoly(id_map, ipts, int(cone_idx) + 1, cv2.LINE_8, shift=4)
            images.append(self._effects(img, eye))
        truth = self._truth(xy, colors, polys_left, id_map, mount)
        return images[0], images[1] if stereo else None, truth


    def _scene_polygons(self, xy, colors, shade, mount, eye, car_pose_map):
        """Painter's list far → near of (depth, cone index or -1, [(pixels (K,2), colour)])."""
        items = []
        near = 0.2
        rng_max = self.params.max_range_m
        for i, (pt, col) in enumerate(zip(xy, colors)):
            parts = self._local[int(col)]
            pts3 = self._local_all[int(col)] + [pt[0], pt[1], 0.0]
            uv, z = self.project(pts3, eye, mount)
            if z.min() < near or math.hypot(pt[0] - mount.x, pt[1] - mount.y) > rng_max:
                continue
            if (uv[:, 0].max() < 0 or uv[:, 0].min() >= self.calib.width
                    or uv[:, 1].max() < 0 or uv[:, 1].min() >= self.calib.height):
                continue
            k, out = 0, []
            lit = np.clip(self._part_colours[int(col)] * (self.gain * shade[i]) * self.tint, 0, 255)
            uv32 = uv.astype(np.float32)
            for part, colour in zip(parts, lit.tolist()):
                hull = cv2.convexHull(uv32[k:k + len(part)]).reshape(-1, 2)
                k += len(part)
                out.append((hull, tuple(colour)))
            items.append((float(z.mean()), i, out))
        rot_c, rot_s = math.cos(car_pose_map[2]), math.sin(car_pose_map[2])
        for quad, colour in self.backgrounds:
            d = quad[:, :2] - car_pose_map[:2]
            base = np.column_stack([rot_c * d[:, 0] + rot_s * d[:, 1],
                                    -rot_s * d[:, 0] + rot_c * d[:, 1], quad[:, 2]])
            uv, z = self.project(base, eye, mount)
            if z.min() < near:
                continue
            items.append((float(z.mean()), -1, [(uv, colour)]))
        items.sort(key=lambda it: -it[0])
        return items

    def _effects(self, img: np.ndarray, eye: int) -> np.ndarray:
        p = self.params
        if p.motion_blur_px > 1:
            kernel = np.full((1, p.motion_blur_px), 1.0 / p.motion_blur_px, np.float32)
            img = cv2.filter2D(img, -1, kernel)
        if p.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), p.blur_sigma_px)
        if self._noise is not None:
            dy, dx = self.rng.integers(0, 32, 2)
            noise = self._noise[eye][dy:dy + img.shape[0], dx:dx + img.shape[1]]
            img = cv2.add(img, noise, dtype=cv2.CV_8U)
        return img

    def _truth(self, xy, colors, polys, id_map, mount) -> RenderTruth:
        c, p = self.calib, self.params
        rows = []
        rot, pos = camera_pose(mount, c.baseline_m, 0)
        for _, i, parts in polys:
            if i < 0:
                continue
            allpts = np.vstack([pts for pts, _ in parts])
            full_area = cv2.contourArea(cv2.convexHull(allpts.astype(np.float32)))
            x1, y1 = np.maximum(allpts.min(axis=0), 0.0)
            x2, y2 = np.minimum(allpts.max(axis=0), [c.width, c.height])
            if x2 <= x1 or y2 <= y1:
                continue
            patch = id_map[int(y1):int(math.ceil(y2)), int(x1):int(math.ceil(x2))]
            vis = np.count_nonzero(patch == i + 1) / max(full_area, 1.0)
            if y2 - y1 < p.min_box_px or vis < p.min_visible_frac:
                continue
            model = CONE_MODELS[int(colors[i])]
            axis_pt = np.array([xy[i, 0], xy[i, 1], 0.25 * model.height])
            depth = float((axis_pt - pos) @ rot[2])
            rows.append((x1, y1, x2, y2, int(colors[i]), xy[i, 0], xy[i, 1],
                         math.hypot(xy[i, 0] - pos[0], xy[i, 1] - pos[1]), depth, min(vis, 1.0)))
        rows.sort(key=lambda r: r[8])  # nearest first
        a = np.array(rows, float).reshape(-1, 10)
        return RenderTruth(boxes=a[:, :4], classes=a[:, 4].astype(np.int64), xy_base=a[:, 5:7],
                           range_m=a[:, 7], depth_m=a[:, 8], visible=a[:, 9])


# --- datasets -------------------------------------------------------------------------------------


def random_cone_layout(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random stretch of track ahead of the car in base_link: blue on the left, yellow on the
    right of a curving centre line, some orange cones and a few stray cones."""
    half_w = rng.uniform(1.5, 2.5)
    spacing = rng.uniform(2.5, 5.0)
    kappa = rng.uniform(-0.08, 0.08)  # curvature 1/m
    ds = 0.1
    fine = np.arange(0.0, rng.uniform(15.0, 35.0), ds)
    head_f = rng.uniform(-0.3, 0.3) + kappa * fine
    x_f = np.concatenate([[0.0], np.cumsum(np.cos(head_f[:-1]) * ds)])
    y_f = rng.uniform(-0.8, 0.8) + np.concatenate([[0.0], np.cumsum(np.sin(head_f[:-1]) * ds)])
    idx = np.arange(int(rng.uniform(1.0, 4.0) / ds), len(fine), int(spacing / ds))
    cx, cy, heading = x_f[idx], y_f[idx], head_f[idx]
    nx, ny = -np.sin(heading), np.cos(heading)
    left = np.column_stack([cx + half_w * nx, cy + half_w * ny])
    right = np.column_stack([cx - half_w * nx, cy - half_w * ny])
    xy = [left, right]
    col = [np.full(len(left), ConeColor.BLUE), np.full(len(right), ConeColor.YELLOW)]
    if rng.random() < 0.4:  # a start/finish gate: two pairs of large orange cones
        d = rng.uniform(3.0, 8.0)
        xy.append(np.array([[d, half_w + 0.3], [d, -half_w - 0.3], [d + 0.6, half_w + 0.3],
                            [d + 0.6, -half_w - 0.3]]))
        col.append(np.full(4, ConeColor.LARGE_ORANGE))
    n_stray = rng.integers(0, 5)
    xy.append(np.column_stack([rng.uniform(2, 25, n_stray), rng.uniform(-10, 10, n_stray)]))
    col.append(rng.choice([ConeColor.ORANGE, ConeColor.BLUE, ConeColor.YELLOW], n_stray))
    return np.vstack(xy), np.concatenate(col).astype(np.int64)


def render_dataset(
    n: int,
    rng: np.random.Generator,
    size: tuple[int, int] = (640, 360),
    calib: StereoCalibration | None = None,
    params: RenderParams | None = None,
) -> tuple[np.ndarray, list[RenderTruth]]:
    """``n`` left images (n, H, W, 3 uint8; ``size`` = (W, H)) of random track scenes with their
    ground truth, for training a detector. The calibration (default: the ZED 2i config) is scaled
    to ``size`` (a stretch if the aspect ratio differs, as resizing camera frames would do);
    camera height, pitch, lighting and backgrounds vary per image."""
    if calib is None:
        calib = load_calibration("zed2i")
    cal = calib.scaled(*size)
    renderer = StereoRenderer(cal, rng, params=params)
    images = np.empty((n, size[1], size[0], 3), np.uint8)
    labels = []
    for k in range(n):
        renderer.randomize_scene(radius_m=rng.uniform(25.0, 70.0))
        mount = CameraMount(x=rng.uniform(0.0, 1.5), y=rng.uniform(-0.2, 0.2),
                            z=rng.uniform(0.6, 1.4), pitch=rng.uniform(0.0, 0.25))
        xy, col = random_cone_layout(rng)
        images[k], _, truth = renderer.render(xy, col, mount=mount, stereo=False)
        labels.append(truth)
    return images, labels
