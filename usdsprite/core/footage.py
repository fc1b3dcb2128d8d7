"""Where a source skeleton's pixels come from (recorded by ``SpriteFootageAPI``)."""

from __future__ import annotations

from dataclasses import dataclass

from usdsprite.errors import InputError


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
