"""Projecting 3D joint positions to image pixels (x right, y down).

Two kinds of camera: an orbit view around the motion (azimuth, elevation,
orthographic or perspective, framed to fit the image), and an explicit
pinhole camera given by world-to-camera and projection matrices (a
UsdGeom.Camera read by :mod:`usdsprite.formats.usdskel3d`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdsprite.errors import InputError

PROJECTIONS = ("orthographic", "perspective")

#: Named views: (azimuth, elevation) in degrees.
VIEWS = {"front": (0.0, 0.0), "back": (180.0, 0.0), "left": (-90.0, 0.0),
         "right": (90.0, 0.0), "top": (0.0, 89.0), "three-quarter": (35.0, 15.0)}


@dataclass(frozen=True)
class OrbitCamera:
    """A camera circling the motion, framed so the whole motion fits the image.

    Attributes
    ----------
    azimuth : float
        Degrees about the up axis; 0 looks at the performer's front (+Z for Y-up
        rigs, -Y for Z-up), positive orbits towards the performer's left.
    elevation : float
        Degrees above the horizon, positive looks down.
    projection : str
        ``"orthographic"`` or ``"perspective"``.
    image_size : (int, int)
        Width and height in pixels.
    fov : float
        Vertical field of view in degrees (perspective only).
    margin : float
        Fraction of the image kept free on each side.
    """

    azimuth: float = 0.0
    elevation: float = 0.0
    projection: str = "orthographic"
    image_size: tuple[int, int] = (1920, 1080)
    fov: float = 40.0
    margin: float = 0.08

    def __post_init__(self):
        if self.projection not in PROJECTIONS:
            raise InputError(f"projection must be one of {', '.join(PROJECTIONS)}, got {self.projection!r}")
        w, h = self.image_size
        if w <= 0 or h <= 0:
            raise InputError(f"image size {w}x{h} is not positive")
        if not 0 < self.fov < 170:
            raise InputError(f"field of view {self.fov} must lie between 0 and 170 degrees")
        if not -90 <= self.elevation <= 90:
            raise InputError(f"elevation {self.elevation} must lie between -90 and 90 degrees")
        if not 0 <= self.margin < 0.5:
            raise InputError(f"margin {self.margin} must lie in [0, 0.5)")

    def as_dict(self) -> dict:
        return {"azimuth": self.azimuth, "elevation": self.elevation, "projection": self.projection,
                "image_size": list(self.image_size), "fov": self.fov, "margin": self.margin}


def to_y_up(points: np.ndarray, up_axis: str) -> np.ndarray:
    """Points in a Y-up frame (Z-up's -Y front becomes +Z)."""
    if up_axis == "Y":
        return points
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return np.stack([x, z, -y], axis=-1)


def _view_basis(azimuth: float, elevation: float) -> np.ndarray:
    az, el = np.radians(azimuth), np.radians(elevation)
    back = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-9:  # looking straight down or up
        right = np.array([np.cos(az), 0.0, -np.sin(az)])
    right /= np.linalg.norm(right)
    cam_up = np.cross(back, right)
    return np.stack([right, cam_up, back])  # rows: camera x, y, z in world


def _fit(uv: np.ndarray, image_size, margin: float) -> np.ndarray:
    """Scale (uniformly) and shift image-plane points (y up) into pixels (y down)."""
    w, h = image_size
    lo, hi = np.nanmin(uv, axis=(0, 1)), np.nanmax(uv, axis=(0, 1))
    span = np.maximum(hi - lo, 1e-9)
    scale = min(w * (1 - 2 * margin) / span[0], h * (1 - 2 * margin) / span[1])
    center = (lo + hi) / 2
    px = np.empty_like(uv)
    px[..., 0] = w / 2 + (uv[..., 0] - center[0]) * scale
    px[..., 1] = h / 2 - (uv[..., 1] - center[1]) * scale
    return px


def project_orbit(points: np.ndarray, camera: OrbitCamera, up_axis: str = "Y") -> np.ndarray:
    """``float64 (F, J, 2)`` pixels of ``points`` ``(F, J, 3)`` seen by ``camera``.

    The framing (scale and shift) is the same for every frame, so motion across
    the image is kept.
    """
    pts = to_y_up(np.asarray(points, dtype=np.float64), up_axis)
    if not np.isfinite(pts).any():
        raise InputError("no finite joint positions to project")
    basis = _view_basis(camera.azimuth, camera.elevation)
    center = np.nanmean(pts.reshape(-1, 3), axis=0)
    view = (pts - center) @ basis.T
    if camera.projection == "perspective":
        radius = np.nanmax(np.linalg.norm(view, axis=-1))
        distance = 1.2 * radius / np.sin(np.radians(camera.fov) / 2) + 1e-9
        depth = distance - view[..., 2]
        uv = view[..., :2] / depth[..., None]
    else:
        uv = view[..., :2]
    return _fit(uv, camera.image_size, camera.margin)


def project_pinhole(points: np.ndarray, world_to_camera: np.ndarray, projection: np.ndarray,
                    image_size) -> np.ndarray:
    """Pixels of world ``points`` ``(F, J, 3)`` through row-vector matrices (USD's layout).

    ``world_to_camera`` and ``projection`` are ``(4, 4)`` or, for an animated
    camera, ``(F, 4, 4)``; ``projection`` maps camera space to normalised
    device coordinates in [-1, 1]. Points behind the camera come back as NaN.
    """
    w, h = image_size
    pts = np.asarray(points, dtype=np.float64)
    n_f = pts.shape[0]
    hom = np.concatenate([pts, np.ones(pts.shape[:-1] + (1,))], axis=-1)
    view = np.broadcast_to(np.asarray(world_to_camera, dtype=np.float64), (n_f, 4, 4))
    proj = np.broadcast_to(np.asarray(projection, dtype=np.float64), (n_f, 4, 4))
    cam = np.einsum("fjk,fkl->fjl", hom, view)
    clip = np.einsum("fjk,fkl->fjl", cam, proj)
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[..., :2] / clip[..., 3:4]
    behind = cam[..., 2] >= 0  # USD cameras look down -Z
    px = np.empty(pts.shape[:-1] + (2,))
    px[..., 0] = (ndc[..., 0] + 1) * 0.5 * w
    px[..., 1] = (1 - ndc[..., 1]) * 0.5 * h
    px[behind] = np.nan
    return px
