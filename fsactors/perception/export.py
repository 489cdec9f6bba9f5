"""Export a trained ConeNet to ONNX (opset 17; dynamic batch and image size)."""

from __future__ import annotations

from pathlib import Path

import torch

from fsactors.perception.model import ConeNet


def export_onnx(model: ConeNet, path: str | Path, input_wh: tuple[int, int] = (640, 384)) -> Path:
    """Write ``model`` as ONNX: input ``images`` (N,3,H,W float32 BGR 0..255), outputs ``heat``,
    ``peak`` (N,5,H/4,W/4) and ``reg`` (N,4,H/4,W/4). Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    dummy = torch.zeros(1, 3, input_wh[1], input_wh[0])
    axes = {0: "batch", 2: "height", 3: "width"}
    torch.onnx.export(model, (dummy,), str(path), opset_version=17, dynamo=False,
                      input_names=["images"], output_names=["heat", "peak", "reg"],
                      dynamic_axes={"images": axes, "heat": axes, "peak": axes, "reg": axes})
    return path


def load_checkpoint(path: str | Path) -> ConeNet:
    """A ConeNet from a training checkpoint (``{"width", "state_dict", ...}``), in eval mode."""
    ck = torch.load(str(path), map_location="cpu", weights_only=True)
    model = ConeNet(width=float(ck["width"]))
    model.load_state_dict(ck["state_dict"])
    return model.eval()
