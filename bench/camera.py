"""Camera benchmark: synthetic stereo rendering speed, SGBM depth cost and accuracy.

Measures, on one core by default (``--threads``): the stereo renderer at 1280x720 (a pair
per frame, a track stretch of ~30 cones, default effects), ``render_dataset`` at 640x360 and
320x320, SGBM at full and half matching resolution, the depth error on a fronto-parallel
textured plane (5 and 10 m), and the per-box depth error of rendered cones (``box_depth`` on the
SGBM depth, against the optical-axis depth of the cone's lower half).

    .venv/bin/python bench/camera.py [--json PATH] [--frames N]
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from fsactors.hw.stereo import StereoDepth, boxes_depth, load_camera_config
from fsactors.sim.camera import StereoRenderer, random_cone_layout, render_dataset


def median_ms(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def plane_pair(calib, depth_m, seed=0):
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (calib.height, calib.width + 64), dtype=np.uint8),
                           (0, 0), 1.2)
    m = np.array([[1.0, 0.0, calib.disparity_px(depth_m)], [0.0, 1.0, 0.0]])
    right = cv2.warpAffine(tex, m, (calib.width, calib.height),
                           flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)
    return np.ascontiguousarray(tex[:, : calib.width]), right


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures to this JSON file")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (default: one core)")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    cfg = load_camera_config("zed2i")
    cal = cfg.calibration
    rng = np.random.default_rng(0)
    res: dict[str, float] = {"opencv_threads": cv2.getNumThreads()}

    renderer = StereoRenderer(cal, rng, cfg.mount)
    scenes = [random_cone_layout(rng) for _ in range(args.frames)]
    res["cones_per_scene"] = float(np.mean([len(s[0]) for s in scenes]))
    it = iter(scenes * 3)
    res["render_ms_1280x720_pair"] = median_ms(lambda: renderer.render(*next(it)), args.frames)
    res["render_fps_1280x720_pair"] = 1e3 / res["render_ms_1280x720_pair"]
    for w, h in ((640, 360), (320, 320)):
        t0 = time.perf_counter()
        render_dataset(args.frames, np.random.default_rng(1), size=(w, h))
        res[f"dataset_images_per_s_{w}x{h}"] = args.frames / (time.perf_counter() - t0)

    left, right, _ = renderer.render(*scenes[0])
    for name, ds in (("full", 1), ("half", 2)):
        sgbm = cfg.sgbm.model_copy(update={"downscale": ds, "num_disparities": 64 // ds})
        sd = StereoDepth(cal, sgbm)
        res[f"sgbm_ms_{name}"] = median_ms(lambda: sd.depth(left, right), max(3, args.frames // 4))
        for z in (5.0, 10.0):
            lp, rp = plane_pair(cal, z)
            d = sd.depth(lp, rp)[40:-40, 80:-20]
            res[f"plane_err_pct_{name}_{z:.0f}m"] = 100 * abs(float(np.nanmedian(d)) - z) / z
        errs = []
        r2 = StereoRenderer(cal, np.random.default_rng(7), cfg.mount)
        for xy, col in scenes[:10]:
            le, ri, gt = r2.render(xy, col)
            est = boxes_depth(sd.depth(le, ri), gt.boxes)
            near = gt.depth_m < 15.0
            errs.append(np.abs(est[near] - gt.depth_m[near]) / gt.depth_m[near])
        e = np.concatenate(errs)
        res[f"cone_depth_err_pct_median_{name}"] = 100 * float(np.nanmedian(e))
        res[f"cone_depth_err_pct_p90_{name}"] = 100 * float(np.nanpercentile(e, 90))
        res[f"cone_depth_valid_frac_{name}"] = float(np.isfinite(e).mean())

    width = max(map(len, res))
    for k, v in res.items():
        print(f"{k:<{width}}  {v:10.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
