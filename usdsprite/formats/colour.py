"""Colour management through OpenImageIO's OCIO support (its built-in config, or ``$OCIO``).

Names are whatever the config knows (``sRGB``, ``linear``, ``ACEScg``, the colour interop ids
``srgb_rec709_scene``, ``lin_rec709_scene``, ``lin_ap1_scene``...); they are resolved to the
config's own name once, and conversions are ``ImageBufAlgo.colorconvert``, never a curve
written by hand. Footage says what it is where the file can (an EXR's or PNG's
``oiio:ColorSpace``, as OpenImageIO reports it); a video is taken as sRGB-encoded Rec.709
(what an 8-bit Rec.709 plate is read as in comp, absent other tags). Every EXR written
declares what its pixels are: ``oiio:ColorSpace`` (OpenImageIO writes it as the
``colorInteropID`` header), and ``chromaticities``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import OpenImageIO as oiio

from usdsprite.errors import InputError

DEFAULT_OUTPUT = "lin_rec709_scene"
VIDEO = "srgb_rec709_scene"


@lru_cache(maxsize=1)
def config() -> oiio.ColorConfig:
    return oiio.ColorConfig()  # honours $OCIO; OpenImageIO's built-in config otherwise


@lru_cache(maxsize=None)
def resolve(name: str) -> str:
    """The config's own name for ``name``; an unknown name is an error naming a few known ones."""
    cfg = config()
    canonical = cfg.resolve(name)
    if cfg.getColorSpaceIndex(canonical) < 0:
        known = ", ".join(sorted(cfg.getColorSpaceNames())[:8])
        raise InputError(f"unknown colour space {name!r} in the OCIO config "
                         f"({cfg.configname() or 'built-in'}); it knows e.g. {known}, and the "
                         "interop ids lin_rec709_scene, srgb_rec709_scene, lin_ap1_scene")
    return canonical


def interop_id(name: str) -> str:
    """What the EXR header should say: the colour interop id, else the config's name."""
    canonical = resolve(name)
    return config().get_color_interop_id(canonical) or canonical


def chromaticities(name: str):
    """``float32 (8,)`` primaries and white of the space, or None when the config has none."""
    c = config().get_chromaticities(resolve(name))
    return np.asarray(c, dtype=np.float32) if c else None


def same(a: str, b: str) -> bool:
    return resolve(a) == resolve(b)


def of_image(spec: oiio.ImageSpec, path: str) -> str:
    """The colour space an image file declares (OpenImageIO reads it from the file)."""
    declared = spec.get_string_attribute("oiio:ColorSpace")
    if declared:
        try:
            return resolve(declared)
        except InputError:
            raise InputError(f"the file declares colour space {declared!r}, which the OCIO "
                             "config does not know; give --input-colorspace", path=path) from None
    return resolve("lin_rec709_scene" if spec.format.basetype in (oiio.HALF, oiio.FLOAT)
                   else "srgb_rec709_scene")


def convert(pixels: np.ndarray, source: str, target: str) -> np.ndarray:
    """``float32 (H, W, C)`` with the colour channels converted ``source`` -> ``target`` (the
    first three; a grey image's one; any further channels, alpha, are kept as they are)."""
    if same(source, target):
        return pixels.astype(np.float32, copy=False)
    if pixels.shape[2] < 3:  # grey: converted as an equal-channel RGB, one channel kept
        grey = convert(np.repeat(pixels[..., :1], 3, axis=2), source, target)[..., :1]
        return np.concatenate([grey, pixels[..., 1:].astype(np.float32)], axis=2)
    rgb = np.ascontiguousarray(pixels[..., :3], dtype=np.float32)
    buf = oiio.ImageBuf(oiio.ImageSpec(rgb.shape[1], rgb.shape[0], 3, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), rgb)
    out = oiio.ImageBufAlgo.colorconvert(buf, resolve(source), resolve(target))
    if out.has_error:
        raise InputError(f"OCIO cannot convert {source!r} to {target!r}: {out.geterror()}")
    result = pixels.astype(np.float32, copy=True)
    result[..., :3] = out.get_pixels(oiio.FLOAT)
    return result


def fps_rational(fps: float) -> np.ndarray:
    """``int32 (2,)``: 24 -> 24/1, 23.976 -> 24000/1001, 29.97 -> 30000/1001."""
    from fractions import Fraction
    f = Fraction(float(fps)).limit_denominator(1001)
    for base in (24, 30, 48, 60, 120):
        if abs(float(fps) - base * 1000 / 1001) < 5e-3:
            f = Fraction(base * 1000, 1001)
    return np.array([f.numerator, f.denominator], dtype=np.int32)
