"""Track files teams already use: EUFS/FSDS CSV, FSSIM YAML and PacSim YAML.

``load_track(path)`` detects the format (``.csv`` with the header row → EUFS, without it (rows
``tag,x,y,direction,x_variance,y_variance,xy_covariance`` from the first line) → FSDS; YAML with
``track:`` → PacSim, with ``cones_left`` → FSSIM; another extension → the reader an installed
package declares for it in the entry-point group ``fsactors.track_formats``, named by the
extension without its dot: ``json = "my_tracks:read"``, a callable ``(path, kind) -> Track``)
and returns a :class:`~fsactors.sim.tracks.Track`; ``save_track(track, path, fmt)`` writes one
(``fmt`` in :data:`FORMATS`). All positions are map-frame metres; yaw in radians, CCW from +x.
FSDS spawns the car at the map's origin facing +x, so an FSDS file has no start row: it reads
with the start pose at the origin, and is written in the start pose's frame. A malformed file
raises :class:`TrackFormatError` naming the file and the line (CSV) or key (YAML).

Derived geometry: cones listed twice are one cone; boundaries keep the file's order where it
reads as a chain of cones (else a nearest-neighbour chain from the start pose) and run along the
start heading; closed circuits get a centre line from the midpoints of the paired boundaries;
gates come from time-keeping posts when the file has them, else from clusters of big orange
cones, else a start line at the start pose. A skidpad or acceleration file (by name or ``kind``)
whose cones fit that FS rule layout (:func:`_match_rule_layout`: the rule's lines fitted to the
cones, the start pose only the first guess) takes its centre line, gates and stop zone from the
rule layout placed by that fit.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import importlib.metadata
import io
import math
from pathlib import Path

import numpy as np
import yaml
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial import cKDTree

from fsactors.mapping.rule_layouts import nearest_on_lines, rule_geometry
from fsactors.messages import ConeColor
from fsactors.sim import tracks as T
from fsactors.sim.tracks import Track

FORMATS = ("eufs", "fsds", "fssim", "pacsim")
EXTENSIONS = {"eufs": ".csv", "fsds": ".csv", "fssim": ".yaml", "pacsim": ".yaml"}
READER_GROUP = "fsactors.track_formats"  # entry points: file extension (no dot) -> reader
EUFS_HEADER = ["tag", "x", "y", "direction", "x_variance", "y_variance", "xy_covariance"]
EUFS_TAGS = {"blue": ConeColor.BLUE, "yellow": ConeColor.YELLOW, "orange": ConeColor.ORANGE,
             "big_orange": ConeColor.LARGE_ORANGE, "unknown": ConeColor.UNKNOWN}
PACSIM_CLASSES = {"blue": ConeColor.BLUE, "yellow": ConeColor.YELLOW, "small-orange": ConeColor.ORANGE,
                  "big-orange": ConeColor.LARGE_ORANGE, "unknown": ConeColor.UNKNOWN}
PACSIM_NONCONES = ("timekeeping", "invisible")
# FSSIM's starting pose is the front wing: base_link (rear axle) lies wheelbase + overhang behind it
FSSIM_WHEELBASE_M = 1.53
GATE_CLUSTER_M = 7.0  # big orange cones closer than this belong to one gate
RULE_MATCH_M = 0.3  # median cone offset accepted as "the file is the FS rule layout"
DUPLICATE_M = 0.05  # cones closer than this are one cone listed twice (e.g. a loop's closing cone)
# a file's own cone order is kept unless two consecutive cones are farther apart than this many
# times the median spacing (and CHAIN_GAP_MIN_M): lists in driving order survive hairpins that
# a nearest-neighbour chain would cut across
CHAIN_GAP_FACTOR = 3.0
CHAIN_GAP_MIN_M = 7.0
START_GATE_AHEAD_M = 1.0  # no timing line in the file: the start line this far ahead of base_link
START_GATE_HALF_M = 2.0  # its half-length where a boundary has no cone
# rule layout fit: initial guesses around the start pose (m along its heading, rad), the trimming
# of the iterations (pairs farther than this are outliers by the end), the timing lines' weight
RULE_FIT_SHIFTS_M = np.arange(-6.0, 6.01, 1.0)
RULE_FIT_TURNS = np.radians([-10.0, -5.0, 0.0, 5.0, 10.0])
RULE_FIT_COARSE_ITERS = 5
RULE_FIT_KEEP = 3
RULE_FIT_ITERS = 100
RULE_FIT_INLIER_M = 0.6
RULE_FIT_GATE_WEIGHT = 10.0
RULE_BOUNDARY_M = 2.0  # a file cone this close to a rule boundary cone lies on that boundary


class TrackFormatError(ValueError):
    """A track file that cannot be read; the message names the file and the line or key."""


# --- loading -------------------------------------------------------------------------------------


def load_track(path: str | Path, kind: str | None = None) -> Track:
    """Read a track file (format auto-detected). ``kind`` overrides the kind guessed from the
    file name (``skidpad``, ``acceleration``/``accel``, ``autocross``, ``trackdrive``, else
    ``custom``)."""
    p = Path(path)
    if not p.is_file():
        raise TrackFormatError(f"{p}: no such file")
    kind = kind or _guess_kind(p.stem)
    if p.suffix.lower() not in (".csv", ".yaml", ".yml"):
        return _load_plugin(p, kind)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise TrackFormatError(f"{p}: unreadable ({e})") from e
    if p.suffix.lower() == ".csv":
        return _load_eufs(p, text, kind)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "?"
        raise TrackFormatError(f"{p}: {where}: invalid YAML ({getattr(e, 'problem', e)})") from e
    if not isinstance(doc, dict):
        raise TrackFormatError(f"{p}: top level must be a mapping")
    if "track" in doc:
        return _load_pacsim(p, doc, kind)
    if "cones_left" in doc or "cones_right" in doc:
        return _load_fssim(p, doc, kind)
    raise TrackFormatError(f"{p}: neither a PacSim ('track') nor an FSSIM ('cones_left') file; "
                           f"keys: {sorted(doc)[:8]}")


def _load_plugin(p: Path, kind: str) -> Track:
    """The track from the reader an installed package declares for ``p``'s extension."""
    ext = p.suffix.lower().removeprefix(".")
    readers = {ep.name.lower(): ep for ep in importlib.metadata.entry_points(group=READER_GROUP)}
    ep = readers.get(ext)
    if ep is None:
        known = ", ".join(["csv", "yaml", "yml", *sorted(readers)])
        raise TrackFormatError(f"{p}: unknown extension {p.suffix!r} (expected one of {known})")
    try:
        track = ep.load()(p, kind)
    except TrackFormatError:
        raise
    except Exception as e:  # noqa: BLE001 - a broken reader is a bad track file to the user
        raise TrackFormatError(f"{p}: the {ext!r} track reader {ep.value} failed: "
                               f"{type(e).__name__}: {e}") from None
    if not isinstance(track, Track):
        raise TrackFormatError(f"{p}: the {ext!r} track reader {ep.value} returned "
                               f"{type(track).__name__}, not a Track")
    return track


def _guess_kind(stem: str) -> str:
    s = stem.lower()
    for key, kind in (("skidpad", "skidpad"), ("accel", "acceleration"), ("autocross", "autocross"),
                      ("trackdrive", "trackdrive")):
        if key in s:
            return kind
    return "custom"


def _float(value, where: str) -> float:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise TrackFormatError(f"{where}: not a number: {value!r}") from None
    if not math.isfinite(f):
        raise TrackFormatError(f"{where}: not finite: {value!r}")
    return f


def _is_cone_row(row: list[str]) -> bool:
    """Whether a CSV row reads as an FSDS/EUFS data row: a known tag, then two numbers."""
    if len(row) < 3 or row[0].strip() not in (*EUFS_TAGS, "car_start"):
        return False
    try:
        float(row[1]), float(row[2])
    except ValueError:
        return False
    return True


def _load_eufs(p: Path, text: str, kind: str) -> Track:
    """EUFS CSV (a header row), or FSDS CSV (the same rows without the header)."""
    rows = list(csv.reader(io.StringIO(text)))
    header = bool(rows) and [c.strip() for c in rows[0]][:3] == EUFS_HEADER[:3]
    if not header and not (rows and _is_cone_row(rows[0])):
        raise TrackFormatError(f"{p}: line 1: expected header {','.join(EUFS_HEADER)} (EUFS) "
                               "or a cone row TAG,X,Y,... (FSDS)")
    ncol = len(rows[0])
    xy, col, start, ignored = [], [], None, {}
    for n, row in enumerate(rows[1:] if header else rows, start=2 if header else 1):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != ncol:
            raise TrackFormatError(f"{p}: line {n}: {len(row)} fields, "
                                   f"{'the header' if header else 'line 1'} has {ncol}")
        tag = row[0].strip()
        vals = [_float(v, f"{p}: line {n}: {h}") for v, h in zip(row[1:], EUFS_HEADER[1:] + ["?"] * ncol)]
        x, y = vals[0], vals[1]
        if tag == "car_start":
            start = (x, y, vals[2] if ncol > 3 else 0.0)
        elif tag in EUFS_TAGS:
            xy.append((x, y))
            col.append(int(EUFS_TAGS[tag]))
        elif tag and tag.replace("_", "").isalnum():
            ignored[tag] = ignored.get(tag, 0) + 1  # helper rows (midpoint, ...), not cones
        else:
            raise TrackFormatError(f"{p}: line {n}: bad tag {tag!r}")
    meta = {"source": str(p), "format": "eufs" if header else "fsds",
            "ignored_rows": sum(ignored.values()), "ignored_tags": ignored}
    if start is None:
        start = (0.0, 0.0, 0.0)  # FSDS: where the car spawns
        if header:
            meta["no_start_pose"] = True
    cones, colors = _cones_array(xy, p, "rows"), np.asarray(col, np.int64)
    blue, yellow = cones[colors == ConeColor.BLUE], cones[colors == ConeColor.YELLOW]
    return _assemble(p, kind, cones, colors, start, blue, yellow, None, [], meta)


def _numbers(val, n: int, where: str) -> list[float] | None:
    """The first ``n`` numbers of a YAML list (None if ``val`` is None)."""
    if val is None:
        return None
    if not isinstance(val, (list, tuple)) or len(val) < n:
        raise TrackFormatError(f"{where}: expected a list of {n} numbers, got {val!r}")
    return [_float(v, where) for v in val[:n]]


def _xy_list(doc: dict, key: str, p: Path, required: bool = False, dims: int = 2) -> np.ndarray:
    if key not in doc or doc[key] is None:
        if required:
            raise TrackFormatError(f"{p}: key '{key}': missing")
        return np.zeros((0, dims))
    val = doc[key]
    if not isinstance(val, list):
        raise TrackFormatError(f"{p}: key '{key}': expected a list of [x, y], got {type(val).__name__}")
    out = []
    for i, item in enumerate(val):
        if not isinstance(item, (list, tuple)) or len(item) < dims:
            raise TrackFormatError(f"{p}: key '{key}[{i}]': expected a list of {dims} numbers, got {item!r}")
        out.append([_float(v, f"{p}: key '{key}[{i}]'") for v in item[:dims]])
    return np.asarray(out, float).reshape(-1, dims)


def _load_fssim(p: Path, doc: dict, kind: str) -> Track:
    left = _xy_list(doc, "cones_left", p, required=True)
    right = _xy_list(doc, "cones_right", p, required=True)
    orange = _xy_list(doc, "cones_orange", p)
    big = _xy_list(doc, "cones_orange_big", p)
    tk = _xy_list(doc, "tk_device", p)
    if len(tk) % 2:
        raise TrackFormatError(f"{p}: key 'tk_device': {len(tk)} posts, expected pairs")
    fw = _numbers(doc.get("starting_pose_front_wing"), 3, f"{p}: key 'starting_pose_front_wing'")
    meta = {"source": str(p), "format": "fssim"}
    if fw is not None:
        x, y, yaw = fw
        off = FSSIM_WHEELBASE_M + T.FRONT_OVERHANG_M
        start = (x - off * math.cos(yaw), y - off * math.sin(yaw), yaw)
    else:
        start, meta["no_start_pose"] = (0.0, 0.0, 0.0), True
    cones = np.vstack([left, right, orange, big])
    colors = np.r_[np.full(len(left), ConeColor.BLUE), np.full(len(right), ConeColor.YELLOW),
                   np.full(len(orange), ConeColor.ORANGE), np.full(len(big), ConeColor.LARGE_ORANGE)]
    posts = [(tk[i], tk[i + 1]) for i in range(0, len(tk), 2)]
    return _assemble(p, kind, cones, colors.astype(np.int64), start, left, right, None, posts, meta)


def _pacsim_lane(track: dict, key: str, p: Path):
    """(positions (N,2), classes) of a PacSim lane list."""
    val = track.get(key)
    if val is None:
        return np.zeros((0, 2)), []
    if not isinstance(val, list):
        raise TrackFormatError(f"{p}: key 'track.{key}': expected a list, got {type(val).__name__}")
    xy, cls = [], []
    for i, item in enumerate(val):
        where = f"{p}: key 'track.{key}[{i}]"
        if not isinstance(item, dict) or "position" not in item:
            raise TrackFormatError(f"{where}': expected {{position: [x, y, z], class: ...}}, got {item!r}")
        pos = item["position"]
        if not isinstance(pos, (list, tuple)) or len(pos) < 2:
            raise TrackFormatError(f"{where}.position': expected [x, y, z], got {pos!r}")
        c = str(item.get("class", "unknown"))
        if c not in PACSIM_CLASSES and c not in PACSIM_NONCONES:
            raise TrackFormatError(f"{where}.class': unknown class {c!r}")
        xy.append([_float(pos[0], f"{where}.position'"), _float(pos[1], f"{where}.position'")])
        cls.append(c)
    return np.asarray(xy, float).reshape(-1, 2), cls


def _load_pacsim(p: Path, doc: dict, kind: str) -> Track:
    track = doc["track"]
    if not isinstance(track, dict):
        raise TrackFormatError(f"{p}: key 'track': expected a mapping")
    lanes = {k: _pacsim_lane(track, k, p) for k in ("left", "right", "unknown", "time_keeping")}
    closed = track.get("lanesFirstWithLastConnected")
    if closed is not None and not isinstance(closed, bool):
        raise TrackFormatError(f"{p}: key 'track.lanesFirstWithLastConnected': expected true/false")
    start_doc = track.get("start", doc.get("start"))
    meta = {"source": str(p), "format": "pacsim", "ignored_rows": 0}
    if start_doc is None:
        start, meta["no_start_pose"] = (0.0, 0.0, 0.0), True
    else:
        if not isinstance(start_doc, dict):
            raise TrackFormatError(f"{p}: key 'track.start': expected {{position, orientation}}")
        if start_doc.get("position") is None:
            raise TrackFormatError(f"{p}: key 'track.start.position': missing")
        pos = _numbers(start_doc["position"], 2, f"{p}: key 'track.start.position'")
        ori = _numbers(start_doc.get("orientation", [0, 0, 0]), 3, f"{p}: key 'track.start.orientation'")
        start = (pos[0], pos[1], ori[2])
    xy, col, bounds = [], [], {}
    posts = []
    for lane, (pts, cls) in lanes.items():
        keep = []
        for q, c in zip(pts, cls):
            if c == "timekeeping":
                posts.append(q)
                continue
            if lane != "unknown":
                keep.append(q)  # invisible helpers still shape the boundary
            if c == "invisible":
                meta["ignored_rows"] += 1
                continue
            xy.append(q)
            col.append(int(PACSIM_CLASSES[c]))
        bounds[lane] = np.asarray(keep, float).reshape(-1, 2)
    if len(posts) % 2:
        raise TrackFormatError(f"{p}: key 'track.time_keeping': {len(posts)} posts, expected pairs")
    gates = [(posts[i], posts[i + 1]) for i in range(0, len(posts), 2)]
    cones = np.asarray(xy, float).reshape(-1, 2)
    return _assemble(p, kind, cones, np.asarray(col, np.int64), start, bounds["left"], bounds["right"],
                     closed, gates, meta)


def _cones_array(xy, p: Path, what: str) -> np.ndarray:
    arr = np.asarray(xy, float).reshape(-1, 2)
    if len(arr) == 0:
        raise TrackFormatError(f"{p}: no cones in {what}")
    return arr


# --- derived geometry ----------------------------------------------------------------------------


def _assemble(p: Path, kind: str, cones, colors, start, left, right, closed, posts, meta) -> Track:
    """Order boundaries, decide closed, build gates and centre line, then the Track."""
    if len(cones) == 0:
        raise TrackFormatError(f"{p}: no cones")
    name = p.stem
    keep = _unique(cones)
    meta = {**meta, "duplicate_cones": len(cones) - len(keep)}  # dropped, for track_checks
    cones, colors = cones[keep], colors[keep]
    left, right = left[_unique(left)], right[_unique(right)]
    fit = _match_rule_layout(kind, cones, start, _gate_mids(posts, cones, colors, start))
    if fit is not None:
        return _rule_track(name, kind, cones, colors, start, posts, meta, *fit)
    sx, sy, syaw = start
    left, right = _order(left, start), _order(right, start)
    if closed is None:
        closed = _looks_closed(left) and _looks_closed(right)
    if len(left) < 2 or len(right) < 2:
        raise TrackFormatError(f"{p}: need at least two cones on each boundary "
                               f"(left {len(left)}, right {len(right)})")
    centerline = T.midline(left, right, closed)
    if not closed:  # an open line starts at the car
        d = np.linalg.norm(centerline - [sx, sy], axis=1)
        centerline = np.vstack([[sx, sy], centerline[int(np.argmin(d)):]])
    if posts:
        gates = [T.orient_gate(a, b, _forward_at(centerline, (a + b) / 2)) for a, b in posts]
    else:
        gates = _gates_from_big_orange(cones[colors == ConeColor.LARGE_ORANGE], centerline)
    if not gates:
        gates, meta = [_start_gate(start, left, right)], {**meta, "start_gate": True}
    gates = _sort_gates(gates, centerline)
    if closed and gates:  # the lap and the boundaries start at the start/finish gate
        g, fwd = (gates[0][0] + gates[0][1]) / 2, T.gate_forward(gates[0])
        centerline = np.roll(centerline, -int(np.argmin(np.linalg.norm(centerline - g, axis=1))), axis=0)
        left, right = _start_after(left, g, fwd), _start_after(right, g, fwd)
    kind = kind if closed or kind in ("skidpad", "acceleration", "custom") else "custom"
    return Track(name, kind, cones, colors, start, gates, bool(closed), centerline, left, right, None, meta)


def _rule_layout(kind: str) -> Track:
    return T.skidpad() if kind == "skidpad" else T.acceleration()


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _kabsch(P: np.ndarray, Q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and shift t minimising sum w |R p + t - q|^2 (weighted Kabsch, no mirror)."""
    w = w / w.sum()
    mp, mq = w @ P, w @ Q
    H = (P - mp).T @ ((Q - mq) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return R, mq - R @ mp


def _match_rule_layout(kind: str, cones: np.ndarray, start, mids: np.ndarray) -> tuple | None:
    """:func:`_fit_rule_layout`, remembered by its inputs' values: a mission run loads its track
    file in several nodes of one process, and the fit is the costly part of a load."""
    if kind not in ("skidpad", "acceleration") or len(cones) < 6:
        return None
    cones, mids = np.ascontiguousarray(cones, float), np.ascontiguousarray(mids, float)
    fit = _fit_cached(kind, cones.tobytes(), tuple(map(float, start)), mids.tobytes())
    if fit is None:
        return None
    R, t, median = fit
    return R.copy(), t.copy(), median


@functools.lru_cache(maxsize=32)
def _fit_cached(kind: str, cones: bytes, start: tuple, mids: bytes) -> tuple | None:
    return _fit_rule_layout(kind, np.frombuffer(cones).reshape(-1, 2), start,
                            np.frombuffer(mids).reshape(-1, 2))


def _fit_rule_layout(kind: str, cones: np.ndarray, start, mids: np.ndarray) -> tuple | None:
    """Fit the FS rule geometry of ``kind`` (:func:`~fsactors.mapping.rule_layouts.rule_geometry`) to the
    file's cones, colours aside (formats colour and group the skidpad's rings differently): ICP
    of the cones onto the rule's lines by weighted Kabsch, trimmed of outliers, the file's
    timing-line midpoints ``mids`` (G,2) paired with the rule's, from initial guesses around the
    start pose (a file's start need not be the rule generator's). Returns ``(R, t, median)``, the
    map taking file coordinates into the rule frame and the cones' median distance to the rule
    lines (m), or None when that median is over RULE_MATCH_M (not the rule layout)."""
    circles, segs, rule_mids = rule_geometry(kind)
    rx, ry, ryaw = _rule_layout(kind).start_pose
    sx, sy, syaw = start
    heading = np.array([math.cos(syaw), math.sin(syaw)])
    mids = mids[np.argsort((mids - [sx, sy]) @ heading)]
    paired = len(mids) == len(rule_mids)
    P = np.vstack([cones, mids]) if paired else cones
    gate_w = np.full(len(mids), RULE_FIT_GATE_WEIGHT)

    def icp(R, t, iters, it0=0):
        for it in range(it0, it0 + iters):
            Q, d = nearest_on_lines(cones @ R.T + t, circles, segs)
            w = (d < max(RULE_FIT_INLIER_M, 3.0 * 0.8**it)).astype(float)
            if w.sum() < 3:
                break
            if paired:
                Q, w = np.vstack([Q, rule_mids]), np.r_[w, gate_w]
            R_new, t_new = _kabsch(P, Q, w)
            done = np.abs(R_new - R).max() < 1e-12 and np.abs(t_new - t).max() < 1e-10
            R, t = R_new, t_new
            if done:
                break
        d = nearest_on_lines(cones @ R.T + t, circles, segs)[1]
        cost = float(np.mean(np.minimum(d, 1.0) ** 2))
        if paired:
            cost += float(np.mean(np.sum((mids @ R.T + t - rule_mids) ** 2, axis=1)))
        return cost, R, t, d

    # a few iterations from every guess, then the best guesses to convergence; the start pose
    # itself first: where the cones leave the fit free (a lane without timing lines, along its
    # length) the tie keeps it
    coarse = []
    for turn in RULE_FIT_TURNS[np.argsort(np.abs(RULE_FIT_TURNS), kind="stable")]:
        R0 = _rot(ryaw - syaw - turn)
        for shift in RULE_FIT_SHIFTS_M[np.argsort(np.abs(RULE_FIT_SHIFTS_M), kind="stable")]:
            t0 = np.array([rx, ry]) - R0 @ (np.array([sx, sy]) + shift * heading)
            coarse.append(icp(R0, t0, RULE_FIT_COARSE_ITERS)[:3])
    order = sorted(range(len(coarse)), key=lambda i: (round(coarse[i][0], 9), i))
    best = None
    for i in order[:RULE_FIT_KEEP]:
        cand = icp(coarse[i][1], coarse[i][2], RULE_FIT_ITERS, RULE_FIT_COARSE_ITERS)
        if best is None or cand[0] < best[0] - 1e-9:
            best = cand
    _, R, t, d = best
    median = float(np.median(d))
    return (R, t, median) if median < RULE_MATCH_M else None


def _rule_track(name: str, kind: str, cones, colors, start, posts, meta, R, t, median) -> Track:
    """The file's cones with the rule layout's driving geometry placed on them by the fit
    ``rule = R @ file + t``: centre line (extended back to a start behind the rule's), the
    file's timing lines (else the rule's), the stop zone (ending at the file's last exit cone
    where the file's exit lane is shorter than the rule's) and the boundaries (the file's cones
    on the rule's left and right boundaries, in the rule's order)."""
    ref = _rule_layout(kind)
    zone = ref.stop_zone.copy()
    half, x0 = float(np.abs(zone[:, 1]).max()), float(zone[:, 0].min())

    def exit_end(xy):  # the last cone along the exit lane (rule frame)
        x = xy[(np.abs(xy[:, 1]) < half + 1.0) & (xy[:, 0] > x0), 0]
        return float(x.max()) if len(x) else math.inf

    file_end = exit_end(cones @ R.T + t)
    if x0 + 2.0 < file_end < exit_end(ref.cones_xy) - 0.5:
        zone[:, 0] = np.minimum(zone[:, 0], file_end)
    ref = dataclasses.replace(ref, stop_zone=zone)
    back = -R.T @ t
    placed = T.transform(ref, float(back[0]), float(back[1]), -math.atan2(R[1, 0], R[0, 0]))
    line = placed.centerline
    u = (line[1] - line[0]) / np.linalg.norm(line[1] - line[0])
    behind = float((np.asarray(start[:2]) - line[0]) @ u)
    if behind < -0.01:
        line = np.vstack([line[0] + np.outer(np.arange(behind, 0.0, 0.5), u), line])
    rule_b = [placed.left, placed.right, placed.cones_of(ConeColor.ORANGE, ConeColor.LARGE_ORANGE)]
    labels = np.concatenate([np.full(len(b), k) for k, b in enumerate(rule_b)])
    d, j = cKDTree(np.vstack(rule_b)).query(cones)
    on = d < RULE_BOUNDARY_M
    left, right = (cones[on & (labels[j] == k)][np.argsort(j[on & (labels[j] == k)], kind="stable")]
                   for k in (0, 1))
    if len(posts) == len(ref.gates):
        gates = _sort_gates([T.orient_gate(a, b, _forward_at(line, (a + b) / 2)) for a, b in posts], line)
    else:
        gates = placed.gates
    meta = {**meta, "rule_layout": True, "rule_fit_median_m": round(median, 4)}
    return Track(name, kind, cones, colors, start, gates, False, line, left, right,
                 placed.stop_zone, meta)


def _gate_mids(posts, cones, colors, start) -> np.ndarray:
    """Midpoints (G,2) of the file's timing lines: its posts, else its big orange gates (split
    left/right of the start heading)."""
    if not posts:
        sx, sy, syaw = start
        heading_line = np.array([[sx, sy], [sx + math.cos(syaw), sy + math.sin(syaw)]])
        posts = _gates_from_big_orange(cones[colors == ConeColor.LARGE_ORANGE], heading_line)
    return np.array([(a + b) / 2 for a, b in posts]).reshape(-1, 2)


def _unique(xy: np.ndarray) -> np.ndarray:
    """Indices of the points (N,2) that are not within DUPLICATE_M of an earlier one, in order."""
    if len(xy) < 2:
        return np.arange(len(xy))
    dup = np.zeros(len(xy), bool)
    for i, j in sorted(cKDTree(xy).query_pairs(DUPLICATE_M)):
        if not dup[i]:
            dup[j] = True
    return np.flatnonzero(~dup)


def _order(b: np.ndarray, start) -> np.ndarray:
    """A boundary in driving order: the file's own order where it reads as a chain of cones
    (see CHAIN_GAP_FACTOR), else a nearest-neighbour chain from the start; then reversed if it
    runs against the start heading at the cone nearest the start."""
    if len(b) < 3:
        return b
    sx, sy, syaw = start
    gaps = np.linalg.norm(np.diff(b, axis=0), axis=1)
    if gaps.max() > max(CHAIN_GAP_FACTOR * np.median(gaps), CHAIN_GAP_MIN_M):
        b = T.order_boundary(b, (sx, sy), syaw)
    i = int(np.argmin(np.linalg.norm(b - [sx, sy], axis=1)))
    k0, k1 = max(i - 2, 0), min(i + 2, len(b) - 1)
    if (b[k1] - b[k0]) @ [math.cos(syaw), math.sin(syaw)] < 0:
        b = b[::-1].copy()
    return b


def _start_gate(start, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A start line START_GATE_AHEAD_M ahead of the start pose, across the lane: its posts at
    the nearest cone's lateral offset each side (START_GATE_HALF_M without cones)."""
    sx, sy, syaw = start
    fwd = np.array([math.cos(syaw), math.sin(syaw)])
    lat = T.rot90(fwd)
    mid = np.array([sx, sy]) + START_GATE_AHEAD_M * fwd

    def reach(b: np.ndarray, sign: float) -> float:
        if len(b) == 0:
            return START_GATE_HALF_M
        off = (b[int(np.argmin(np.linalg.norm(b - mid, axis=1)))] - mid) @ lat * sign
        return float(off) if off > 0.5 else START_GATE_HALF_M

    return mid + reach(left, 1.0) * lat, mid - reach(right, -1.0) * lat


def _start_after(b: np.ndarray, g: np.ndarray, fwd: np.ndarray) -> np.ndarray:
    """A closed boundary rolled to start at the cone nearest the gate, ahead of it."""
    d = np.linalg.norm(b - g, axis=1) + np.where((b - g) @ fwd > 0, 0.0, 1e6)
    return np.roll(b, -int(np.argmin(d)), axis=0)


def _looks_closed(b: np.ndarray) -> bool:
    if len(b) < 6:
        return False
    gaps = np.linalg.norm(np.diff(b, axis=0), axis=1)
    return bool(np.linalg.norm(b[-1] - b[0]) < max(3.0 * np.median(gaps), 6.0))


def _forward_at(centerline: np.ndarray, q) -> np.ndarray:
    i = int(np.argmin(np.linalg.norm(centerline - q, axis=1)))
    j0, j1 = max(0, i - 1), min(len(centerline) - 1, i + 1)
    d = centerline[j1] - centerline[j0]
    return d / max(np.linalg.norm(d), 1e-9)


def _gates_from_big_orange(big: np.ndarray, centerline: np.ndarray) -> list:
    """One gate per cluster of big orange cones: posts = mean of the cones on each side."""
    if len(big) < 2:
        return []
    labels = fcluster(linkage(big, "single"), GATE_CLUSTER_M, criterion="distance")
    gates = []
    for lab in np.unique(labels):
        pts = big[labels == lab]
        c = pts.mean(axis=0)
        fwd = _forward_at(centerline, c)
        lat = (pts - c) @ T.rot90(fwd)
        if (lat > 0).any() and (lat < 0).any():
            gates.append((pts[lat > 0].mean(axis=0), pts[lat < 0].mean(axis=0)))
    return gates


def _sort_gates(gates: list, centerline: np.ndarray) -> list:
    """Gates in driving order along the centre line."""
    if len(gates) < 2:
        return gates
    tree = cKDTree(centerline)
    idx = [tree.query((a + b) / 2)[1] for a, b in gates]
    return [gates[i] for i in np.argsort(idx, kind="stable")]


# --- saving --------------------------------------------------------------------------------------


def save_track(track: Track, path: str | Path, fmt: str | None = None) -> Path:
    """Write ``track`` as ``fmt`` (one of :data:`FORMATS`; default: ``eufs`` for .csv, else
    required). Floats are written with full precision (exact round trip; FSDS: up to the
    rounding of the move into the start pose's frame)."""
    p = Path(path)
    fmt = fmt or ("eufs" if p.suffix.lower() == ".csv" else None)
    if fmt not in FORMATS:
        raise ValueError(f"save_track: fmt must be one of {FORMATS}, got {fmt!r}")
    p.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "eufs":
        p.write_text(_eufs_text(track))
    elif fmt == "fsds":
        p.write_text(_eufs_text(in_start_frame(track), header=False))
    elif fmt == "fssim":
        p.write_text(yaml.safe_dump(_fssim_doc(track), sort_keys=False, default_flow_style=None))
    else:
        p.write_text(yaml.safe_dump(_pacsim_doc(track), sort_keys=False, default_flow_style=None))
    return p


def in_start_frame(track: Track) -> Track:
    """``track`` moved so that its start pose is the origin, facing +x (FSDS's frame)."""
    sx, sy, syaw = track.start_pose
    c, s = math.cos(syaw), math.sin(syaw)
    # p' = R(-yaw) (p - start) = R(-yaw) p - R(-yaw) start
    moved = T.transform(track, -(c * sx + s * sy), -(-s * sx + c * sy), -syaw)
    return dataclasses.replace(moved, start_pose=(0.0, 0.0, 0.0))


def _eufs_text(track: Track, header: bool = True) -> str:
    """EUFS rows: the header, the cones and the ``car_start`` row; FSDS (``header=False``): the
    cones alone."""
    tag_of = {int(v): k for k, v in EUFS_TAGS.items()}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(EUFS_HEADER)
    for (x, y), c in zip(track.cones_xy, track.cones_color):
        w.writerow([tag_of[int(c)], repr(float(x)), repr(float(y)), 0.0, 0.01, 0.01, 0.0])
    if header:
        sx, sy, syaw = track.start_pose
        w.writerow(["car_start", repr(sx), repr(sy), repr(syaw), 0.0, 0.0, 0.0])
    return buf.getvalue()


def _fl(a) -> list:
    return [[float(v) for v in row] for row in np.asarray(a, float).reshape(-1, 2)]


def _fssim_doc(track: Track) -> dict:
    col = track.cones_color
    sx, sy, syaw = track.start_pose
    off = FSSIM_WHEELBASE_M + T.FRONT_OVERHANG_M
    return {
        "cones_left": _fl(track.cones_xy[col == ConeColor.BLUE]),
        "cones_right": _fl(track.cones_xy[col == ConeColor.YELLOW]),
        "cones_orange": _fl(track.cones_xy[col == ConeColor.ORANGE]),
        "cones_orange_big": _fl(track.cones_xy[col == ConeColor.LARGE_ORANGE]),
        "tk_device": [p for g in track.gates for p in _fl(np.vstack(g))],
        "starting_pose_front_wing": [sx + off * math.cos(syaw), sy + off * math.sin(syaw), syaw],
    }


def _pacsim_doc(track: Track) -> dict:
    cls_of = {int(v): k for k, v in PACSIM_CLASSES.items()}
    tree = cKDTree(track.cones_xy)
    used = np.zeros(len(track.cones_xy), bool)

    def lane(points):
        out = []
        for q in points:
            d, i = tree.query(q)
            c = "invisible" if d > 1e-9 else cls_of[int(track.cones_color[i])]
            if d <= 1e-9:
                used[i] = True
            out.append({"position": [float(q[0]), float(q[1]), 0.0], "class": c})
        return out

    left, right = lane(track.left), lane(track.right)
    unknown = [{"position": [float(q[0]), float(q[1]), 0.0], "class": cls_of[int(c)]}
               for q, c, u in zip(track.cones_xy, track.cones_color, used) if not u]
    tk = [{"position": [float(q[0]), float(q[1]), 0.0], "class": "timekeeping"}
          for g in track.gates for q in g]
    sx, sy, syaw = track.start_pose
    return {"track": {
        "version": 1.0,
        "lanesFirstWithLastConnected": bool(track.closed),
        "start": {"position": [sx, sy, 0.0], "orientation": [0.0, 0.0, syaw]},
        "left": left, "right": right, "time_keeping": tk, "unknown": unknown,
    }}
