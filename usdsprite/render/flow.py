"""Optical-flow blends across a jump: the frames on both sides warped towards each other.

A crossfade shows two poses at once; warping each frame part of the way along the
dense flow between them (OpenCV's DIS flow, Kroeger et al. 2016) before blending
moves the figure from one pose to the other instead, which hides the cut better,
as video textures blend their transitions (Schodl et al. 2000).
"""

from __future__ import annotations

import cv2
import numpy as np


def _grey(pixels: np.ndarray) -> np.ndarray:
    rgb = np.clip(np.nan_to_num(pixels[..., :3].astype(np.float32)), 0, 1)
    y = rgb @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32) if rgb.shape[2] == 3 else rgb[..., 0]
    return (np.power(y, 1 / 2.2) * 255 + 0.5).astype(np.uint8)


def flow_blend(old: np.ndarray, new: np.ndarray, weight_new: float) -> np.ndarray:
    """``old`` and ``new`` (H, W, C) float pixels, blended ``weight_new`` of the way, each
    warped along the flow from ``old`` to ``new`` by its share of the way."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    flow = dis.calc(_grey(old), _grey(new), None)  # old(x) ~ new(x + flow(x))
    h, w = flow.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    a = weight_new
    # backward maps: a pixel x of the in-between frame comes from old at x - a*flow, new at x + (1-a)*flow
    old_w = cv2.remap(old.astype(np.float32), gx - a * flow[..., 0], gy - a * flow[..., 1],
                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    new_w = cv2.remap(new.astype(np.float32), gx + (1 - a) * flow[..., 0], gy + (1 - a) * flow[..., 1],
                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if old_w.ndim == 2:
        old_w, new_w = old_w[..., None], new_w[..., None]
    return (1 - a) * old_w + a * new_w
