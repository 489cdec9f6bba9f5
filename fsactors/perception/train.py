"""Train ConeNet on synthetic renders (or a YOLO-format dataset such as FSOCO) and export ONNX.

    python -m fsactors.perception.train --minutes 20 --out fsactors/models/conenet.onnx

Training samples random crops (``crop``, biased towards cones, flipped half the time) from a pool
of rendered 640x384 images that is refreshed as it goes; AdamW with a time-based cosine schedule
(the budget is wall-clock minutes). Every ``eval_every_s`` the model is scored on a held-out
validation render set (its own seed) with pycocotools; the best checkpoint by the paper's fitness
is kept (``<out>.pt``) and exported to ONNX at the end. The log is JSON lines.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from fsactors.perception.centernet import decode
from fsactors.perception.datasets import SyntheticPool, YoloFolder
from fsactors.perception.evaluate import coco_metrics, fitness
from fsactors.perception.export import export_onnx
from fsactors.perception.letterbox import to_nchw
from fsactors.perception.model import ConeNet, count_parameters, focal_loss, reg_loss
from fsactors.perception.synthetic import STRIDE, centernet_targets, random_crop, render_set

VAL_SEED = 7_000_001  # validation renders; the benchmark's test split uses another seed


class TrainConfig(BaseModel):
    """Hyper-parameters (the genetic search mutates the float/int ones)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: float = Field(1.0, gt=0.2, le=4.0)
    lr: float = Field(3e-3, gt=0.0, le=0.1)
    weight_decay: float = Field(1e-4, ge=0.0, le=0.1)
    size_weight: float = Field(1.0, gt=0.0, le=10.0)  # weight of the log-size L1 term
    batch: int = Field(16, ge=1, le=256)
    crop_w: int = Field(320, ge=64, le=2048, multiple_of=32)
    crop_h: int = Field(192, ge=64, le=2048, multiple_of=32)
    focus: float = Field(0.8, ge=0.0, le=1.0)  # probability a crop is centred near a cone
    warmup_frac: float = Field(0.03, ge=0.0, le=0.5)
    pool: int = Field(256, ge=8, le=100_000)  # rendered images kept
    refresh_per_step: int = Field(2, ge=0, le=256)  # new renders per step
    input_w: int = Field(640, ge=64, multiple_of=32)
    input_h: int = Field(384, ge=64, multiple_of=32)


def predict(model: ConeNet, images: np.ndarray, score_threshold: float = 0.05,
            batch: int = 8) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Detections (boxes, scores, classes) of a torch model on (N,H,W,3) uint8 images."""
    out = []
    model.eval()
    device = next(model.parameters()).device
    with torch.inference_mode():
        for i in range(0, len(images), batch):
            x = torch.from_numpy(np.concatenate([to_nchw(im) for im in images[i:i + batch]]))
            heat, peak, reg = (t.cpu().numpy() for t in model(x.to(device)))
            out += [decode(heat[k], peak[k], reg[k], score_threshold=score_threshold)
                    for k in range(len(heat))]
    return out


def validation_set(n: int, input_wh: tuple[int, int], seed: int = VAL_SEED):
    """``n`` held-out renders (images, boxes, classes) from their own seed."""
    return render_set(n, input_wh, seed)


def evaluate_model(model: ConeNet, val) -> dict:
    imgs, boxes, classes = val
    dets = predict(model, imgs)
    return coco_metrics(boxes, classes, [d[0] for d in dets], [d[1] for d in dets],
                        [d[2] for d in dets])


def _batch(source, cfg: TrainConfig, rng: np.random.Generator):
    xs, heats, inds, regs, masks = [], [], [], [], []
    out_hw = (cfg.crop_h // STRIDE, cfg.crop_w // STRIDE)
    for _ in range(cfg.batch):
        img, b, c = source.pick()
        img, b, c = random_crop(img, b, c, (cfg.crop_w, cfg.crop_h), rng, cfg.focus)
        h, i, r, m = centernet_targets(b, c, out_hw)
        xs.append(to_nchw(img)), heats.append(h), inds.append(i), regs.append(r), masks.append(m)
    t = torch.from_numpy
    return (t(np.concatenate(xs)), t(np.stack(heats)), t(np.stack(inds)), t(np.stack(regs)),
            t(np.stack(masks)))


def train(cfg: TrainConfig, budget_s: float, *, seed: int = 0, val=None, out: Path | None = None,
          log=None, eval_every_s: float = 120.0, data: str | None = None,
          init: str | None = None, device: str = "cpu") -> tuple[ConeNet, dict]:
    """Train for ``budget_s`` seconds of wall time; returns the best model (by fitness on
    ``val``; the last model when ``val`` is None) and its metrics. With ``out``, the best
    checkpoint is saved to ``out.with_suffix('.pt')`` at each evaluation."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    input_wh = (cfg.input_w, cfg.input_h)
    source = YoloFolder(data, rng, input_wh) if data else SyntheticPool(rng, cfg.pool, input_wh)
    model = ConeNet(cfg.width)
    if init:
        model.load_state_dict(torch.load(init, map_location="cpu", weights_only=True)["state_dict"])
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    best, best_metrics, best_state, step = -1.0, {}, None, 0
    t0 = last_eval = time.monotonic()

    def emit(rec):
        if log is not None:
            log.write(json.dumps(rec) + "\n")
            log.flush()

    def evaluate_and_keep(elapsed):
        nonlocal best, best_metrics, best_state
        m = evaluate_model(model, val)
        f = fitness(m)
        emit({"step": step, "t": round(elapsed, 1), "fitness": round(f, 4),
              **{k: m[k] for k in ("map50", "map50_95", "recall", "per_class_ap50")}})
        if f > best:
            best, best_metrics = f, {**m, "fitness": f, "step": step}
            best_state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
            if out is not None:
                torch.save({"width": cfg.width, "state_dict": best_state,
                            "config": cfg.model_dump(), "metrics": best_metrics},
                           str(out.with_suffix(".pt")))
        model.train()

    model.train()
    while True:
        elapsed = time.monotonic() - t0
        frac = elapsed / budget_s
        if frac >= 1.0:
            break
        lr = cfg.lr * (frac / cfg.warmup_frac if frac < cfg.warmup_frac else
                       0.5 * (1 + math.cos(math.pi * (frac - cfg.warmup_frac)
                                            / (1 - cfg.warmup_frac))) * 0.98 + 0.02)
        for g in opt.param_groups:
            g["lr"] = lr
        source.refresh(cfg.refresh_per_step)
        x, heat_t, ind, reg_t, mask = (t.to(device) for t in _batch(source, cfg, rng))
        heat, _, reg = model(x)
        l_heat = focal_loss(heat, heat_t)
        l_reg = reg_loss(reg, ind, reg_t, mask, cfg.size_weight)
        loss = l_heat + l_reg
        if not torch.isfinite(loss):
            raise FloatingPointError(f"non-finite loss at step {step}")
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % 50 == 0:
            emit({"step": step, "t": round(elapsed, 1), "lr": round(lr, 6),
                  "heat": round(l_heat.item(), 4), "reg": round(l_reg.item(), 4)})
        if val is not None and time.monotonic() - last_eval > eval_every_s:
            evaluate_and_keep(elapsed)
            last_eval = time.monotonic()
    if val is not None:
        evaluate_and_keep(time.monotonic() - t0)
        model.cpu().load_state_dict(best_state)
    model.cpu().eval()
    return model, best_metrics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fsactors train-detector", description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=20.0, help="wall-clock training budget")
    ap.add_argument("--out", default="fsactors/models/conenet.onnx", help="ONNX output path")
    ap.add_argument("--data", default=None, help="YOLO-format dataset folder (e.g. FSOCO) "
                    "instead of synthetic renders")
    ap.add_argument("--init", default=None, help="start from this checkpoint (.pt)")
    ap.add_argument("--config", default=None, help="JSON file of TrainConfig fields")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--val-images", type=int, default=100)
    ap.add_argument("--eval-every-s", type=float, default=120.0)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--device", default="cpu", help="torch device, e.g. cuda")
    ap.add_argument("--log", default=None, help="JSON-lines log (default: <out>.log)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = TrainConfig(**(json.loads(Path(args.config).read_text()) if args.config else {}))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    val = validation_set(args.val_images, (cfg.input_w, cfg.input_h))
    with open(args.log or out.with_suffix(".log"), "a") as log:
        log.write(json.dumps({"config": cfg.model_dump(), "seed": args.seed,
                              "minutes": args.minutes}) + "\n")
        model, metrics = train(cfg, args.minutes * 60.0, seed=args.seed, val=val, out=out,
                               log=log, eval_every_s=args.eval_every_s, data=args.data,
                               init=args.init, device=args.device)
        export_onnx(model, out, (cfg.input_w, cfg.input_h))
        log.write(json.dumps({"exported": str(out), "parameters": count_parameters(model),
                              "best": {k: metrics.get(k) for k in ("fitness", "map50",
                                                                  "map50_95", "recall", "step")}})
                  + "\n")
    print(json.dumps({"onnx": str(out), "metrics": {k: metrics.get(k) for k in
                                                    ("fitness", "map50", "map50_95", "recall")}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
