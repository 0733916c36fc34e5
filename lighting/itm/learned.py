"""The learned ITM model (resources/models/itm.onnx, trained by tools/train_itm.py), run by onnxruntime.

The frame is reduced to the model's 128×64 input (``features.model_inputs``); the model predicts
log y, the radiance of each cell's saturated part in clip units; ``features.expand`` puts the extra
energy back into the saturated pixels of the full-resolution frame. One 1024×512 frame takes a few
tens of milliseconds on 2 cores. Nothing is downloaded: a missing model is an InputError.
"""
from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import numpy as np

from panocomp.engine.errors import InputError

from . import features as F

MODEL_DIR = Path(str(resources.files("panocomp.resources") / "models"))
MODEL_PATH = MODEL_DIR / "itm.onnx"


def model_available(path: Path = MODEL_PATH) -> bool:
    return Path(path).is_file()


@functools.lru_cache(maxsize=2)
def _session(path: str):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 2
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])


def learned_itm(ldr: np.ndarray, model_path: Path = MODEL_PATH) -> np.ndarray:
    """(H, W, 3) uint8 sRGB LDR → (H, W, 3) float32 linear HDR (clip level = 1)."""
    model_path = Path(model_path)
    if not model_path.is_file():
        raise InputError("the learned ITM model is missing; run tools/train_itm.py or use "
                         "method 'classical'", model_path)
    ldr = np.asarray(ldr, np.uint8)
    lin = F.linearise(ldr)
    mask = F.soft_mask(ldr)
    if not mask.any():
        return lin
    lin_low, m_low, w_low = F.lowres_stack(ldr, lin)
    x = F.inputs_from_low(lin_low, m_low, w_low)[None]
    sess = _session(str(model_path))
    log_y = sess.run(None, {sess.get_inputs()[0].name: x})[0][0]
    log_y = np.clip(np.nan_to_num(log_y, nan=0.0, posinf=F.MAX_LOG_GAIN, neginf=0.0), 0.0, F.MAX_LOG_GAIN)
    y_low = np.exp(log_y).transpose(1, 2, 0)
    return F.expand(lin, mask, y_low)
