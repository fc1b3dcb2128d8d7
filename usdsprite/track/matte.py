"""Alpha mattes of the person, GrabCut (Rother et al. 2004) seeded from the tracked skeleton.

Thin bands along the limbs are certain foreground, wider bands probable foreground,
the rest of a box around the skeleton probable background, and everything farther
away certain background; GrabCut then settles the boundary on the colours of the
frame. Pure numpy and OpenCV.
"""

from __future__ import annotations

import cv2
import numpy as np

from usdsprite.core.skeleton import Topology


def matte(image_bgr: np.ndarray, joints: np.ndarray, topology: Topology, limb_width: float,
          iterations: int = 3, work_size: int = 360) -> np.ndarray:
    """``uint8 (H, W)`` alpha (0 or 255) of the person whose joints ``(J, 2)`` are given.

    ``limb_width`` is the expected thickness of a limb in pixels (a tenth of the
    skeleton's height is a fair guess). GrabCut runs on the box around the person scaled
    down to at most ``work_size`` pixels a side (its cost grows with the pixels; a person
    filling a 4K frame takes no longer than one in a small plate), and the matte is scaled
    back up to the frame.
    """
    h, w = image_bgr.shape[:2]
    ok = np.isfinite(joints).all(axis=1)
    if ok.sum() < 2:
        return np.zeros((h, w), np.uint8)
    pts = joints[ok]
    margin = int(2 * limb_width) + 8
    x0, y0 = np.maximum(np.floor(pts.min(axis=0)).astype(int) - margin, 0)
    x1, y1 = np.minimum(np.ceil(pts.max(axis=0)).astype(int) + margin + 1, [w, h])
    if x1 - x0 < 8 or y1 - y0 < 8:
        return np.zeros((h, w), np.uint8)
    crop = np.ascontiguousarray(image_bgr[y0:y1, x0:x1])
    k = min(1.0, work_size / max(crop.shape[:2]))
    full = crop.shape[:2]
    if k < 1.0:
        crop = cv2.resize(crop, (max(8, round(full[1] * k)), max(8, round(full[0] * k))),
                          interpolation=cv2.INTER_AREA)
    mask = np.full(crop.shape[:2], cv2.GC_PR_BGD, np.uint8)
    local = (joints - [x0, y0]) * [crop.shape[1] / full[1], crop.shape[0] / full[0]]
    limb_width = limb_width * k
    thick = max(3, int(limb_width))
    thin = max(1, int(limb_width / 4))
    for a, b in topology.limbs:
        if ok[a] and ok[b]:
            pa, pb = tuple(np.rint(local[a]).astype(int)), tuple(np.rint(local[b]).astype(int))
            cv2.line(mask, pa, pb, cv2.GC_PR_FGD, thick)
    for a, b in topology.limbs:
        if ok[a] and ok[b]:
            pa, pb = tuple(np.rint(local[a]).astype(int)), tuple(np.rint(local[b]).astype(int))
            cv2.line(mask, pa, pb, cv2.GC_FGD, thin)
    mask[:2, :] = mask[-2:, :] = cv2.GC_BGD
    mask[:, :2] = mask[:, -2:] = cv2.GC_BGD
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    try:
        cv2.grabCut(crop, mask, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    except cv2.error:  # a degenerate crop (one colour): keep the seeds
        pass
    fg = np.where((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD), 255, 0).astype(np.uint8)
    if fg.shape != full:
        fg = np.where(cv2.resize(fg, (full[1], full[0]), interpolation=cv2.INTER_LINEAR) >= 128,
                      255, 0).astype(np.uint8)
    out = np.zeros((h, w), np.uint8)
    out[y0:y1, x0:x1] = fg
    return out
