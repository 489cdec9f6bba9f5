"""Post-training int8 quantisation of a ConeNet ONNX model with onnxruntime: static, QDQ format,
per-channel int8 weights and uint8 activations, their ranges calibrated (min/max) on synthetic
renders of the training distribution (their own seed, not the validation or test split). On x86
CPUs with VNNI the convolutions then run in int8.

    python -m fsactors.perception.quantize [--model fsactors/models/conenet.onnx]
        [--out fsactors/models/conenet_int8.onnx] [--images 64]

Score the result with ``bench/perception.py --model OUT`` before using it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from fsactors.perception.backends import DEFAULT_MODEL, FP32_MODEL
from fsactors.perception.letterbox import to_nchw
from fsactors.perception.synthetic import render_set

CALIB_SEED = 5_500_001  # calibration renders (training uses 0.., validation 7_000_001)


def calibration_images(n: int, input_wh: tuple[int, int] = (640, 384),
                       seed: int = CALIB_SEED) -> list[np.ndarray]:
    """``n`` renders at the detector's working size, padded to ``input_wh``, as 1x3xHxW."""
    return [to_nchw(img) for img in render_set(n, input_wh, seed)[0]]


def quantize(src: str | Path, dst: str | Path, images: list[np.ndarray]) -> Path:
    """Write the int8 model of ONNX ``src`` to ``dst``, calibrated on ``images``."""
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                          QuantType, quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not images:
        raise ValueError("calibration needs at least one image")
    import onnx

    if any(n.op_type in ("QuantizeLinear", "DequantizeLinear") for n in onnx.load(str(src)).graph.node):
        raise ValueError(f"{src} is quantised already: give the fp32 model")

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter({"images": x} for x in images)

        def get_next(self):
            return next(self._it, None)

    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fsa-quant-") as d:
        pre = Path(d) / "pre.onnx"
        # the input size is dynamic: symbolic shape inference cannot finish, ONNX's own does
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        quantize_static(str(pre), str(dst), Reader(), quant_format=QuantFormat.QDQ,
                        per_channel=True, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax)
    return dst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(FP32_MODEL), help="the fp32 ONNX model")
    ap.add_argument("--out", default=str(DEFAULT_MODEL))
    ap.add_argument("--images", type=int, default=64, help="calibration renders")
    args = ap.parse_args()
    out = quantize(args.model, args.out, calibration_images(args.images))
    print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
