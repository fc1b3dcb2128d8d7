"""EXR frames through OpenImageIO: read a source frame, write an output frame, check it.

OpenImageIO never raises: a ``None`` or ``False`` comes with ``geterror()``, and reads
are lazy, so every step is checked and turned into one error naming the file and
frame (FIELD-NOTES: a truncated source otherwise becomes a half-black frame).
Header attributes are ints, floats and strings only (doubles, matrices and arrays
are dropped silently); the compression is read back after writing, since an
unknown name silently becomes zip.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from usdsprite.errors import InputError, OutputError
from usdsprite.formats.files import temporary_beside

COMPRESSIONS = ("none", "rle", "zip", "zips", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab")

# The copy that keeps compressed pixels as they are works through the classic OpenEXR
# library only (FIELD-NOTES: ~150 frames/s at 1080p); set before any EXR is opened.
oiio.attribute("openexr:core", 0)


def _error(obj=None) -> str:
    try:
        text = (obj.geterror() if obj is not None else "") or oiio.geterror()
    except UnicodeDecodeError:  # seen on damaged files: the message is not UTF-8
        text = "damaged file"
    text = (text or "unknown OpenImageIO error").strip().splitlines()
    return text[0][:200] if text else "unknown OpenImageIO error"


def read_pixels(path: str, frame: int, half: bool = False) -> tuple[np.ndarray, oiio.ImageSpec]:
    """``float32`` (or, with ``half``, ``float16``) ``(H, W, C)`` pixels of the data window,
    and the spec. An EXR is read quietly: OpenEXR prints what it finds wrong in a damaged
    file (three lines on stderr for a truncated one, one on stdout from the Python package)
    before the error this raises, which says it in one line."""
    if path.lower().endswith(".exr"):
        with _quiet():
            return _read_openexr(path, half) or _read_oiio(path, frame, half)
    return _read_oiio(path, frame, half)


def _read_oiio(path: str, frame: int, half: bool):
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise InputError(f"cannot read source frame {frame}: {_error(buf)}", path=path)
    pixels = buf.get_pixels(oiio.HALF if half else oiio.FLOAT)
    if pixels is None or buf.has_error:
        raise InputError(f"cannot read source frame {frame}: {_error(buf)}", path=path)
    return np.asarray(pixels), oiio.ImageSpec(buf.spec())


_QUIET = threading.Lock()


@contextlib.contextmanager
def _quiet():
    """stdout and stderr held back for a moment, one thread at a time (the capture is
    process-wide); what was printed is dropped."""
    from usdsprite.formats.files import captured_output
    with _QUIET, captured_output(1), captured_output(2):
        yield


def _read_openexr(path: str, half: bool):
    """The pixels through the OpenEXR package, whose decoder takes 0.05 CPU-seconds a 1080p
    zip frame against OpenImageIO's 0.07 (a conversion is mostly decode and encode): for a
    single-part scanline file of float RGB or RGBA only; None for anything else, or any
    failure, which OpenImageIO then reads or reports."""
    inp = oiio.ImageInput.open(path)
    if inp is None:
        oiio.geterror()
        return None
    spec = oiio.ImageSpec(inp.spec())
    several = inp.seek_subimage(1, 0)
    inp.close()
    names = tuple(spec.channelnames)
    if (several or spec.deep or spec.tile_width or names not in (("R", "G", "B", "A"), ("R", "G", "B"))
            or spec.format.basetype not in (oiio.HALF, oiio.FLOAT)):
        return None
    import OpenEXR
    try:
        px = OpenEXR.File(path, separate_channels=False).channels()["".join(names)].pixels
    except Exception:  # noqa: BLE001 - OpenImageIO reads it again and says what is wrong
        return None
    if px.shape != (spec.height, spec.width, len(names)) or px.dtype not in (np.float16, np.float32):
        return None
    return np.ascontiguousarray(px, dtype=np.float16 if half else np.float32), spec


class Rational(tuple):
    """A header attribute of EXR type rational (``framesPerSecond``)."""

    def __new__(cls, num, den):
        return super().__new__(cls, (int(num), int(den)))


class Floats(tuple):
    """A header attribute of fixed float count (``chromaticities``: 8)."""

    def __new__(cls, values):
        return super().__new__(cls, (float(v) for v in values))


def _attributes(spec: oiio.ImageSpec, attrs: dict) -> None:
    for key, value in attrs.items():
        if isinstance(value, Rational):
            spec.attribute(key, oiio.TypeDesc("rational"), np.array(value, dtype=np.int32))
            continue
        if isinstance(value, Floats):
            spec.attribute(key, oiio.TypeDesc(f"float[{len(value)}]"), np.array(value, dtype=np.float32))
            continue
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, (int, np.integer)):
            spec.attribute(key, int(value))
        elif isinstance(value, (float, np.floating)):
            spec.attribute(key, float(value))
        else:
            spec.attribute(key, str(value))


def _real(target: Path) -> Path:
    """Where a frame really goes: a symbolic link is written through, not replaced."""
    return Path(os.path.realpath(target)) if target.is_symlink() else target


def _temporary(target: Path) -> Path:
    return temporary_beside(_real(target), ".exr")


def _finish(tmp: Path, target: Path, compression: str) -> None:
    """Check what was written (an independent open, the compression), then rename."""
    inp = oiio.ImageInput.open(str(tmp))
    if inp is None:
        raise OutputError(f"the written frame does not read back: {_error()}", path=target)
    written = inp.spec().get_string_attribute("compression")
    inp.close()
    if written.split(":")[0] != compression:
        raise OutputError(f"OpenImageIO wrote {written!r} compression, not {compression!r}", path=target)
    os.replace(tmp, _real(target))


def copy_frame(source: str, frame: int, target: Path, attrs: dict, compression: str | None) -> bool:
    """Copy a source EXR into ``target`` with new header attributes, pixels untouched.

    Returns False (and leaves nothing) when the fast path cannot be used: another
    ``compression`` is wanted, or OpenImageIO refuses the copy.
    """
    inp = oiio.ImageInput.open(source)
    if inp is None:
        raise InputError(f"cannot open source frame {frame}: {_error()}", path=source)
    if compression not in (None, inp.spec().get_string_attribute("compression").split(":")[0]):
        inp.close()
        return False
    tmp = _temporary(target)
    ok = False
    try:
        spec = oiio.ImageSpec(inp.spec())
        _attributes(spec, attrs)
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise OutputError(f"cannot write: {_error(out)}", path=target)
        with _quiet():  # a damaged source: OpenEXR's own lines held back (the decode says it)
            ok = out.copy_image(inp)
        closed = out.close()
        if not (ok and closed):
            return False
        _finish(tmp, target, spec.get_string_attribute("compression").split(":")[0])
        return True
    finally:
        inp.close()
        if tmp.exists():
            tmp.unlink()


def write_frame(pixels: np.ndarray, spec: oiio.ImageSpec, target: Path, attrs: dict,
                compression: str, half: bool) -> None:
    """Write ``pixels`` (H, W, C) with ``spec``'s windows and channels, atomically."""
    write_parts([(None, pixels, spec)], target, attrs, compression, half)


def is_whole(path: Path) -> bool:
    """True when every part of the EXR reads to its last chunk (a frame cut short by a
    crash, a full disk or a copy has a header that reads and pixels that do not)."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return False
    try:
        sub = 0
        while inp.seek_subimage(sub, 0):
            spec = inp.spec()
            if spec.tile_width:
                x = spec.x + (spec.width - 1) // spec.tile_width * spec.tile_width
                y = spec.y + (spec.height - 1) // spec.tile_height * spec.tile_height
                data = inp.read_tile(x, y, spec.z, oiio.FLOAT)
            else:
                data = inp.read_scanline(spec.y + spec.height - 1, spec.z, oiio.FLOAT)
            if data is None or inp.has_error:
                inp.geterror()
                return False
            sub += 1
        return sub > 0
    finally:
        inp.close()


def header_value(path: Path, key: str):
    """An attribute of an existing EXR, or None (unreadable file included)."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return None
    value = inp.spec().getattribute(key)
    inp.close()
    return value


_OPENEXR_COMPRESSION = {
    "none": "NO_COMPRESSION", "rle": "RLE_COMPRESSION", "zip": "ZIP_COMPRESSION",
    "zips": "ZIPS_COMPRESSION", "piz": "PIZ_COMPRESSION", "pxr24": "PXR24_COMPRESSION",
    "b44": "B44_COMPRESSION", "b44a": "B44A_COMPRESSION", "dwaa": "DWAA_COMPRESSION",
    "dwab": "DWAB_COMPRESSION"}
# what OpenImageIO's spec holds about the file itself, not metadata to carry over
_SPEC_OWN = ("oiio:", "openexr:", "compression", "PixelAspectRatio", "DateTime", "capDate", "name",
             "screenWindow", "YResolution", "XResolution", "ResolutionUnit")


def _plain_spec(spec: oiio.ImageSpec, attrs: dict) -> bool:
    """A single scanline part whose metadata are plain numbers and strings: OpenEXR's own
    writer takes it (about 30 % less CPU a frame than OpenImageIO's, measured on piz)."""
    if spec.tile_width or spec.get_int_attribute("oiio:subimages", 1) > 1:
        return False
    return all(a.type.basetype in (oiio.INT, oiio.FLOAT, oiio.STRING) and a.type.arraylen == 0
               and a.type.aggregate == 1 for a in spec.extra_attribs
               if not a.name.startswith(_SPEC_OWN) and a.name not in attrs)


def _write_openexr(tmp: Path, pixels: np.ndarray, spec: oiio.ImageSpec, attrs: dict,
                   compression: str, half: bool, target: Path) -> None:
    """One scanline part through the OpenEXR package, with the header OpenImageIO would write
    (the windows, the source's plain metadata, ``attrs``, colorInteropID, capDate)."""
    import fractions
    import time

    import OpenEXR
    header = {}
    for a in spec.extra_attribs:
        if not a.name.startswith(_SPEC_OWN) and a.name not in attrs:
            header[a.name] = a.value
    header.update({
        "compression": getattr(OpenEXR, _OPENEXR_COMPRESSION[compression]),
        "type": OpenEXR.scanlineimage,
        "lineOrder": OpenEXR.INCREASING_Y,
        "dataWindow": (np.array([spec.x, spec.y], np.int32),
                       np.array([spec.x + spec.width - 1, spec.y + spec.height - 1], np.int32)),
        "displayWindow": (np.array([spec.full_x, spec.full_y], np.int32),
                          np.array([spec.full_x + spec.full_width - 1,
                                    spec.full_y + spec.full_height - 1], np.int32)),
        "pixelAspectRatio": float(spec.get_float_attribute("PixelAspectRatio", 1.0)),
        "screenWindowCenter": np.zeros(2, np.float32),
        "screenWindowWidth": 1.0,
        "capDate": time.strftime("%Y:%m:%d %H:%M:%S"),
    })
    for key, value in attrs.items():
        if key == "oiio:ColorSpace":
            header["colorInteropID"] = str(value)
        elif key == "DateTime":
            header["capDate"] = str(value)
        elif isinstance(value, Rational):
            header[key] = fractions.Fraction(*value)
        elif isinstance(value, Floats):
            header[key] = tuple(float(v) for v in value)
        elif isinstance(value, (bool, np.bool_)):
            header[key] = int(value)
        elif isinstance(value, (int, np.integer)):
            header[key] = int(value)
        elif isinstance(value, (float, np.floating)):
            header[key] = float(value)
        else:
            header[key] = str(value)
    dtype = np.float16 if half else np.float32
    names = list(spec.channelnames)
    data = pixels.reshape(spec.height, spec.width, len(names))
    if names in (["R", "G", "B"], ["R", "G", "B", "A"]):
        # one interleaved group: the package splits it as it encodes (no copy per channel:
        # 20 ms of CPU less a 1080p frame, 7 % of a piz conversion)
        channels = {"".join(names): np.ascontiguousarray(data, dtype=dtype)}
    else:
        channels = {name: np.ascontiguousarray(data[..., c], dtype=dtype) for c, name in enumerate(names)}
    try:
        OpenEXR.File(header, channels).write(str(tmp))
    except Exception as exc:  # the package raises RuntimeError / TypeError with a message
        raise OutputError(f"cannot write: {str(exc).splitlines()[0][:200]}", path=target) from None


def write_parts(parts: list[tuple[str | None, np.ndarray, oiio.ImageSpec]], target: Path,
                attrs: dict, compression: str, half: bool) -> None:
    """Write an EXR of one or more parts (``[(part name or None, pixels, spec), ...]``),
    atomically, then check it (:func:`_finish`)."""
    if len(parts) > 1:
        # OpenImageIO's multi-part files with chromaticities do not read back (OpenEXR refuses
        # them): there the colour interop id alone says what the pixels are
        attrs = {k: v for k, v in attrs.items() if k != "chromaticities"}
    specs = []
    for name, pixels, spec in parts:
        spec = oiio.ImageSpec(spec)
        for stale in ("colorInteropID", "chromaticities", "oiio:ColorSpace"):
            spec.erase_attribute(stale)  # the source's say what the source was, not this frame
        spec.set_format(oiio.HALF if half else oiio.FLOAT)
        spec.attribute("compression", compression)
        if name:
            spec.attribute("name", name)
        _attributes(spec, attrs)
        specs.append(spec)
    tmp = _temporary(target)
    try:
        if len(parts) == 1 and _plain_spec(specs[0], attrs):
            _write_openexr(tmp, parts[0][1], specs[0], attrs, compression, half, target)
            _finish(tmp, target, compression)
            return
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), tuple(specs) if len(specs) > 1 else specs[0]):
            raise OutputError(f"cannot write: {_error(out)}", path=target)
        for i, (_, pixels, _) in enumerate(parts):
            if i and not out.open(str(tmp), specs[i], "AppendSubimage"):
                raise OutputError(f"cannot write part {i}: {_error(out)}", path=target)
            # half pixels into a half file go straight through, with no conversion
            data = pixels if (half and pixels.dtype == np.float16) else pixels.astype(np.float32, copy=False)
            if not out.write_image(np.ascontiguousarray(data)):
                raise OutputError(f"cannot write: {_error(out)}", path=target)
        if not out.close():
            raise OutputError(f"cannot write: {_error(out)}", path=target)
        _finish(tmp, target, compression)
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=target) from exc
    finally:
        if tmp.exists():
            tmp.unlink()
