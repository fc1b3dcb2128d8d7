"""Synthetic footage with known joints: a textured stick figure driven by real motion capture.

Used by the tests (tracking accuracy against ground truth) and by ``usdsprite demo``
(footage to track, made reproducibly from the CMU motion capture in ``samples/``).

Every limb is a textured band and every joint a textured disk; each moves rigidly
with the skeleton (placed with sub-pixel affine warps), over a textured static
background, drawn far to near, so limbs really pass in front of each other. The
true joint positions and, per frame and joint, whether something nearer covers
the joint's centre are returned with the frames.
"""

from __future__ import annotations

import cv2
import numpy as np

from usdsprite.core.projection import OrbitCamera, _view_basis, project_orbit, to_y_up
from usdsprite.core.skeleton import HUMAN15

RADIUS = 14  # joint disks, pixels at 1080 lines (scaled with the image, at least 8)
WIDTH = 22  # half-width of the limb bands, pixels at 1080 lines (scaled likewise)


def _texture(rng, h, w, scale):
    noise = rng.uniform(0, 255, (h // scale + 2, w // scale + 2)).astype(np.float32)
    tex = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    fine = rng.uniform(-40, 40, (h, w)).astype(np.float32)
    return np.clip(tex + cv2.GaussianBlur(fine, (3, 3), 0), 0, 255).astype(np.uint8)


def render(points3d: np.ndarray, size=(1920, 1080), azimuth=35.0, seed=0, topology=HUMAN15):
    """Frames ``uint8 (F, H, W)``, true joints ``(F, J, 2)``, covered flags ``(F, J)`` and
    the figure's true masks ``bool (F, H, W)``, of ``topology``'s joints ``(F, J, 3)``."""
    rng = np.random.default_rng(seed)
    w, h = size
    RADIUS = max(8, round(globals()["RADIUS"] * h / 1080))  # noqa: N806
    WIDTH = max(8, round(globals()["WIDTH"] * h / 1080))  # noqa: N806
    cam = OrbitCamera(azimuth=azimuth, elevation=5, image_size=size, margin=0.1)
    px = project_orbit(points3d, cam)
    depth = (to_y_up(points3d, "Y") @ _view_basis(cam.azimuth, cam.elevation).T)[..., 2]
    background = _texture(rng, h, w, 24) // 4 + 40  # dim and coarse: the figure stands out
    limbs, n_j = topology.limbs, topology.n_joints
    limb_tex = [_texture(rng, WIDTH * 2, 160, 6) for _ in range(len(limbs))]
    joint_tex = [_texture(rng, 2 * RADIUS + 4, 2 * RADIUS + 4, 3) for _ in range(n_j)]
    disk = np.zeros((2 * RADIUS + 4, 2 * RADIUS + 4), np.uint8)
    cv2.circle(disk, (RADIUS + 2, RADIUS + 2), RADIUS, 255, -1, lineType=cv2.LINE_AA)
    frames = np.empty((len(px), h, w), np.uint8)
    covered = np.zeros((len(px), n_j), bool)
    masks = np.zeros((len(px), h, w), bool)
    for f in range(len(px)):
        img = background.copy()
        ids = np.full((h, w), -1, np.int16)
        limb_z = [depth[f, [a, b]].mean() for a, b in limbs]
        items = [(z, "limb", k) for k, z in enumerate(limb_z)]
        # a joint's disk lies on the limbs it joins: just nearer than the nearest of them
        items += [(max([depth[f, j]] + [limb_z[k] for k, (a, b) in enumerate(limbs)
                                        if j in (a, b)]) + 1e-6, "joint", j) for j in range(n_j)]
        for _, kind, k in sorted(items):  # far (low z) first: the camera looks down -z
            if kind == "limb":
                a, b = limbs[k]
                p, q = px[f, a], px[f, b]
                d = q - p
                length = max(np.hypot(*d), 1.0)
                u = d / length
                n = np.array([-u[1], u[0]])
                tex = limb_tex[k]
                # texture x along the limb (scaled to its length), y across it
                src = np.float32([[0, 0], [tex.shape[1], 0], [0, tex.shape[0]]])
                dst = np.float32([p - n * WIDTH, p + d - n * WIDTH, p + n * WIDTH])
                mask_src = np.full(tex.shape, 255, np.uint8)
            else:
                c = px[f, k]
                tex, mask_src = joint_tex[k], disk
                o = RADIUS + 2
                src = np.float32([[0, 0], [1, 0], [0, 1]])
                dst = np.float32([c - o, c - o + [1, 0], c - o + [0, 1]])
            lo = np.floor(dst.min(axis=0) - 2 * WIDTH).astype(int)
            hi = np.ceil(dst.max(axis=0) + 2 * WIDTH + (tex.shape[1] if kind == "limb" else 0)).astype(int)
            x0, y0 = max(lo[0], 0), max(lo[1], 0)
            x1, y1 = min(hi[0], w), min(hi[1], h)
            if x1 <= x0 or y1 <= y0:
                continue
            M = cv2.getAffineTransform(src, dst - np.float32([x0, y0]))
            patch = cv2.warpAffine(tex, M, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR)
            alpha = cv2.warpAffine(mask_src, M, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR)
            roi = img[y0:y1, x0:x1]
            a = alpha.astype(np.float32) / 255
            roi[:] = (roi * (1 - a) + patch * a + 0.5).astype(np.uint8)
            ids[y0:y1, x0:x1][alpha > 128] = (100 + k) if kind == "joint" else k
        for j in range(n_j):
            x, y = np.rint(px[f, j]).astype(int)
            if 0 <= x < w and 0 <= y < h:
                covered[f, j] = ids[y, x] != 100 + j
        frames[f] = img
        masks[f] = ids >= 0
    return frames, px, covered, masks


def colourise(frames: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``uint8 (F, H, W, 3)`` BGR: the grey frames with a cool background and a warm figure
    (the grey level, which the tracker follows, kept as the pixels' luma)."""
    levels = np.arange(256, dtype=np.float32)
    lut = lambda k: np.clip(levels * k, 0, 255).astype(np.uint8)  # noqa: E731
    bg = [lut(1.15), lut(1.0), lut(0.75)]   # B, G, R: teal
    fig = [lut(0.55), lut(0.85), lut(1.35)]  # orange
    out = np.empty(frames.shape + (3,), np.uint8)
    for f in range(len(frames)):
        g = frames[f]
        for c in range(3):
            out[f, ..., c] = np.where(masks[f], fig[c][g], bg[c][g])
    return out


def write_png_sequence(frames: np.ndarray, folder, first: int = 1, name: str = "plate") -> str:
    """Write frames (grey, or BGR) as ``folder/name.####.png`` from ``first``; return the pattern."""
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(frames):
        cv2.imwrite(str(folder / f"{name}.{first + i:04d}.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return str(folder / f"{name}.####.png")
