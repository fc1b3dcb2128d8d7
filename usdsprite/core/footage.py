"""Where a source skeleton's pixels come from (recorded by ``SpriteFootageAPI``), and how a
variable-frame-rate video's frames are placed on a constant-rate grid.

A phone records frames when it can: their times are uneven (a 30 fps clip has frames 33 ms
apart, then a stall of 200 ms, then 33 again). Frame numbers need a constant rate, so each
frame number ``g`` of the footage is the time ``g / fps`` and shows the decoded frame whose
presentation time is nearest (what a player shows there, to half a frame); ``fps`` is the
user's, or by default the rate the video runs at where it runs steadily (:func:`steady_rate`). Where the video is faster than the
grid some decoded frames are never shown (dropped); where it is slower a grid frame shows
the one before again (repeated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdsprite.core.skeleton import format_ranges, ranges_of
from usdsprite.errors import InputError


def is_variable(times) -> bool:
    """Frames not evenly spaced: any interval differs from the typical one by a tenth."""
    gaps = np.diff(np.asarray(times, dtype=np.float64))
    if len(gaps) < 2:
        return False
    typical = float(np.median(gaps))
    return bool(np.abs(gaps - typical).max() > 0.1 * typical)


#: Rates a camera runs at: a steady rate within 0.5 % of one of them is taken to be it.
CAMERA_RATES = (23.976, 24.0, 25.0, 29.97, 30.0, 47.952, 48.0, 50.0, 59.94, 60.0, 100.0, 119.88,
                120.0, 240.0)


def steady_rate(times) -> float:
    """The rate a variable-rate video runs at where it runs steadily: one over its median
    frame interval, taken to the camera rate it is within 0.5 % of. (The average rate, frames
    over duration, would drop frames wherever the camera ran at its rate, as soon as it
    stalled once.)"""
    rate = 1.0 / float(np.median(np.diff(np.asarray(times, dtype=np.float64))))
    near = min(CAMERA_RATES, key=lambda r: abs(r - rate))
    return near if abs(near - rate) <= 0.005 * rate else rate


def constant_rate_grid(times, end: float, fps: float) -> np.ndarray:
    """Per grid frame ``g`` (time ``g / fps``, over ``[0, end)``), the decoded frame (index into
    ascending ``times``, seconds) whose time is nearest; ties go to the earlier frame."""
    times = np.asarray(times, dtype=np.float64)
    grid = np.arange(max(1, int(round(end * fps)))) / float(fps)
    after = np.clip(np.searchsorted(times, grid), 0, len(times) - 1)
    before = np.clip(after - 1, 0, len(times) - 1)
    nearer_before = np.abs(grid - times[before]) <= np.abs(times[after] - grid)
    return np.where(nearer_before, before, after).astype(np.int64)


def grid_note(decoded, n_decoded: int, fps: float, first_frame: int = 0) -> str:
    """One line: how a variable-rate video was placed on its grid, with the frames that were
    dropped (decoded frames, counted from 0) and repeated (footage frame numbers)."""
    decoded = np.asarray(decoded, dtype=np.int64)
    dropped = np.setdiff1d(np.arange(n_decoded), decoded)
    repeated = first_frame + np.flatnonzero(np.r_[False, decoded[1:] == decoded[:-1]])
    return (f"variable frame rate video: its {n_decoded} frames placed on a {fps:g} fps grid of "
            f"{len(decoded)} by their timestamps; {len(dropped)} decoded frames dropped"
            + (f" ({format_ranges(ranges_of(dropped), 4)})" if len(dropped) else "")
            + f", {len(repeated)} frames repeat the one before"
            + (f" ({format_ranges(ranges_of(repeated), 4)})" if len(repeated) else ""))


@dataclass(frozen=True)
class Footage:
    """Footage a source skeleton was tracked from.

    Attributes
    ----------
    path : str
        Video file, or image-sequence pattern (``####``, ``%04d`` or ``$F4``).
    frame_range : (int, int)
        First and last frame number, inclusive.
    resolution : (int, int)
        Width and height in pixels.
    fps : float
        Frames per second.
    matte_path : str
        Image-sequence pattern of the person's alpha matte, or ``""``.
    color_space : str
        What the footage's pixels are (an OCIO colour space name, e.g. ``srgb_rec709_scene``),
        or ``""`` when the files are to say.
    """

    path: str
    frame_range: tuple[int, int]
    resolution: tuple[int, int]
    fps: float
    matte_path: str = ""
    color_space: str = ""
    #: a variable-rate video placed on a grid: per frame, the decoded frame it shows; () if none
    decoded: tuple = ()

    def __post_init__(self):
        first, last = (int(v) for v in self.frame_range)
        if last < first:
            raise InputError(f"footage frame range {first}-{last} is empty")
        w, h = (int(v) for v in self.resolution)
        if w <= 0 or h <= 0:
            raise InputError(f"footage resolution {w}x{h} is not positive")
        if not float(self.fps) > 0:
            raise InputError(f"footage frame rate {self.fps} is not positive")
        object.__setattr__(self, "frame_range", (first, last))
        object.__setattr__(self, "resolution", (w, h))
        object.__setattr__(self, "fps", float(self.fps))
