"""3D joint motion (from motion capture or a DCC rig) before it is mapped and projected."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdsprite.errors import InputError

#: Rates a measured frame time is snapped to (BVH stores 0.0083333 for 120 fps).
STANDARD_RATES = (23.976, 24.0, 25.0, 29.97, 30.0, 48.0, 50.0, 59.94, 60.0, 100.0, 120.0, 240.0)


def snap_rate(fps: float, tolerance: float = 1e-3) -> float:
    """``fps`` snapped to a standard rate within a relative ``tolerance``."""
    for rate in STANDARD_RATES:
        if abs(fps - rate) <= tolerance * rate:
            return rate
    return float(fps)


@dataclass(frozen=True)
class Motion3D:
    """World-space joint positions of a 3D rig over time.

    Attributes
    ----------
    names : tuple of str
        Joint names (or UsdSkel joint paths), ``J`` of them.
    parents : int64 (J,)
        Parent index per joint, -1 for a root.
    positions : float64 (F, J, 3)
        World-space positions, in the rig's own units.
    fps : float
        Frames per second.
    up_axis : str
        ``"Y"`` or ``"Z"``.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    positions: np.ndarray
    fps: float
    up_axis: str = "Y"

    def __post_init__(self):
        pos = np.asarray(self.positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[1] != len(self.names) or pos.shape[2] != 3:
            raise InputError(f"positions have shape {pos.shape}, expected (F, {len(self.names)}, 3)")
        if pos.shape[0] == 0:
            raise InputError("the motion has no frames")
        if self.up_axis not in ("Y", "Z"):
            raise InputError(f"up axis must be Y or Z, got {self.up_axis!r}")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "parents", np.asarray(self.parents, dtype=np.int64))

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    def resampled(self, fps: float) -> "Motion3D":
        """The motion at another frame rate, by linear interpolation of positions.

        Interpolating positions rather than rotations shortens bones by a
        fraction of a percent between samples at mocap rates (120 fps), far
        below what a 2D projection shows.
        """
        fps = float(fps)
        if not fps > 0:
            raise InputError(f"frame rate must be positive, got {fps}")
        duration = (self.n_frames - 1) / self.fps
        n_out = int(np.floor(duration * fps + 1e-9)) + 1
        src = np.arange(n_out) * (self.fps / fps)
        i0 = np.minimum(np.floor(src).astype(np.int64), self.n_frames - 1)
        i1 = np.minimum(i0 + 1, self.n_frames - 1)
        w = (src - i0)[:, None, None]
        pos = self.positions[i0] * (1 - w) + self.positions[i1] * w
        return Motion3D(self.names, self.parents, pos, fps, self.up_axis)
