"""EXR frames through OpenImageIO: read a source frame, write an output frame, check it.

OpenImageIO never raises: a ``None`` or ``False`` comes with ``geterror()``, and reads
are lazy, so every step is checked and turned into one error naming the file and
frame (a truncated source otherwise becomes a half-black frame, and the write still
returns True).
Header attributes are ints, floats and strings only (doubles, matrices and arrays
are dropped silently); the compression is read back after writing, since an
unknown name silently becomes zip.

Writers: a pure retime copies the source's chunks behind a new header
(:func:`_copy_chunks`); a single scanline part is written by the OpenEXR package with the
header OpenImageIO would write (:func:`_openexr_header`), half-float PIZ by
:mod:`usdsprite.render.piz` with that header serialised as the package writes it; other
kinds (multi-part, tiled, other metadata) by OpenImageIO.
"""

from __future__ import annotations

import os
import struct
import threading
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from usdsprite.errors import InputError, OutputError
from usdsprite.io.atomic import temporary_beside

COMPRESSIONS = ("none", "rle", "zip", "zips", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab")


def unknown_compression(name: str) -> str | None:
    """What is wrong with ``name`` as an EXR compression (the closest one suggested), or None."""
    if name in COMPRESSIONS:
        return None
    import difflib
    near = difflib.get_close_matches(name, COMPRESSIONS, n=1, cutoff=0.5)
    return (f"unknown EXR compression {name!r}" + (f" (did you mean {near[0]}?)" if near else "")
            + f"; one of {', '.join(COMPRESSIONS)}")


def _error(obj=None) -> str:
    try:
        text = (obj.geterror() if obj is not None else "") or oiio.geterror()
    except UnicodeDecodeError:  # seen on damaged files: the message is not UTF-8
        text = "damaged file"
    text = (text or "unknown OpenImageIO error").strip().splitlines()
    return text[0][:200] if text else "unknown OpenImageIO error"


def read_pixels(path: str, frame: int, half: bool = False) -> tuple[np.ndarray, oiio.ImageSpec]:
    """``float32`` (or, with ``half``, ``float16``) ``(H, W, C)`` pixels of the data window,
    and the spec. OpenEXR prints what it finds wrong in a damaged file (three lines on
    stderr for a truncated one, one on stdout from the Python package) before the error this
    raises, which says it in one line: the render reads and copies inside
    :func:`~usdsprite.io.capture.libraries_silenced`, which drops those lines."""
    if path.lower().endswith(".exr"):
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


class Matrix33(tuple):
    """A header attribute of EXR type m33f (9 floats, row by row)."""

    def __new__(cls, values):
        return super().__new__(cls, (float(v) for v in values))


def _attributes(spec: oiio.ImageSpec, attrs: dict) -> None:
    for key, value in attrs.items():
        if isinstance(value, Matrix33):
            spec.attribute(key, oiio.TypeDesc("matrix33"), np.array(value, dtype=np.float32))
            continue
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


# --- the pixels as they are: a new header before the source's own chunks -------------------

_MAGIC = b"\x76\x2f\x31\x01"
#: Scanlines per chunk, and the name, of each compression (the header's byte).
_CHUNKS = {0: (1, "none"), 1: (1, "rle"), 2: (1, "zips"), 3: (16, "zip"), 4: (32, "piz"),
           5: (16, "pxr24"), 6: (32, "b44"), 7: (32, "b44a"), 8: (32, "dwaa"), 9: (256, "dwab")}


def _header_attributes(data: bytes):
    """``(name, type, value)`` byte strings of a single-part scanline EXR's header attributes
    and where the header ends; None for any other kind (tiled, deep, multi-part, long
    names) or a header that does not parse."""
    if len(data) < 9 or data[:4] != _MAGIC or int.from_bytes(data[4:8], "little") != 2:
        return None  # version 2 with no flags: a plain single-part scanline file
    attrs, i = [], 8
    try:
        while data[i] != 0:
            j = data.index(b"\0", i, i + 32)
            k = data.index(b"\0", j + 1, j + 33)
            size = int.from_bytes(data[k + 1:k + 5], "little", signed=True)
            if size < 0 or k + 5 + size > len(data):
                return None
            attrs.append((data[i:j], data[j + 1:k], data[k + 5:k + 5 + size]))
            i = k + 5 + size
    except (IndexError, ValueError):
        return None
    return attrs, i + 1


#: The render's attributes that OpenImageIO writes in an EXR header under another name.
_EXR_NAMES = {"oiio:ColorSpace": "colorInteropID", "DateTime": "capDate"}


def _encoded(key: str, value):
    """``(name, type, value)`` of one of the render's attributes as OpenImageIO writes it in an
    EXR header (:data:`_EXR_NAMES`); None for one it does not write this way."""
    if key in _EXR_NAMES:
        return _EXR_NAMES[key].encode(), b"string", str(value).encode()
    if isinstance(value, Rational):
        return key.encode(), b"rational", struct.pack("<iI", *value)
    if isinstance(value, Matrix33):
        return key.encode(), b"m33f", struct.pack("<9f", *value)
    if isinstance(value, Floats):
        return (b"chromaticities", b"chromaticities", struct.pack("<8f", *value)) \
            if key == "chromaticities" and len(value) == 8 else None
    if isinstance(value, (bool, int, np.integer)) and -2 ** 31 <= int(value) < 2 ** 31:
        return key.encode(), b"int", struct.pack("<i", int(value))
    if isinstance(value, (float, np.floating)):
        return key.encode(), b"float", struct.pack("<f", float(value))
    if isinstance(value, str):
        return key.encode(), b"string", value.encode()
    return None


def _serialised(attrs: dict) -> bytes:
    """An EXR header from ``{name: (type, value)}`` byte strings: the attributes in name
    order, as OpenEXR writes them, and the closing zero byte."""
    return b"".join(key + b"\0" + kind + b"\0" + struct.pack("<i", len(value)) + value
                    for key, (kind, value) in sorted(attrs.items())) + b"\0"


#: The most of a source read to find its header and offset table; a larger header (rare)
#: is left to OpenImageIO's copy.
_HEAD_BYTES = 1 << 20


def _copy_range(src: int, dst: int, offset: int, count: int) -> None:
    """``count`` bytes of ``src`` from ``offset`` onto the end of ``dst``, inside the kernel
    (no copy through this process's memory, whose fresh pages the kernel gives one thread
    at a time), else through a buffer."""
    while count > 0:
        try:
            done = os.copy_file_range(src, dst, count, offset)
        except OSError:  # another file system, an old kernel: in blocks through memory
            os.lseek(src, offset, os.SEEK_SET)
            while count > 0:
                block = os.read(src, min(count, 1 << 22))
                if not block:
                    raise OSError("the source ended early")
                os.write(dst, block)
                count -= len(block)
            return
        if done == 0:
            raise OSError("the source ended early")
        offset += done
        count -= done


def _copy_chunks(source: str, tmp: Path, attrs: dict, compression: str | None):
    """Write ``tmp`` as the single-part scanline EXR ``source`` with ``attrs`` in its header and
    its chunks as they are (byte for byte, their offsets moved by the header's new length).
    Returns the compression's name; False when another ``compression`` is wanted; None when
    the file is not of that plain kind, or its chunks are not each where its offset table
    says and whole, or an attribute is not one written this way (OpenImageIO's copy then
    does it, or says what is wrong). The chunks are copied by the kernel and nothing holds
    the interpreter, where OpenImageIO's ``copy_image`` holds it (two workers copied no
    faster than one, 0.49 of a plain file copy)."""
    try:
        src = os.open(source, os.O_RDONLY)
    except OSError:
        return None
    try:
        size = os.fstat(src).st_size
        head = os.pread(src, min(size, _HEAD_BYTES), 0)
        parsed = _header_attributes(head)
        if parsed is None:
            return None
        items, end = parsed
        have = {name: (kind, value) for name, kind, value in items}
        comp, window = have.get(b"compression"), have.get(b"dataWindow")
        if (comp is None or window is None or len(comp[1]) != 1 or comp[1][0] not in _CHUNKS
                or window[0] != b"box2i" or len(window[1]) != 16
                or have.get(b"lineOrder", (b"", b"\0"))[1] != b"\0"):
            return None
        lines, name = _CHUNKS[comp[1][0]]
        if compression not in (None, name):
            return False
        _, y0, _, y1 = struct.unpack("<4i", window[1])
        n = (y1 - y0) // lines + 1
        table_end = end + 8 * n
        if y1 < y0 or table_end > len(head):
            return None
        offsets = np.frombuffer(head, "<u8", n, end).astype(np.int64)
        for k, off in enumerate(offsets.tolist()):
            chunk = os.pread(src, 8, off) if table_end <= off <= size - 8 else b""
            if len(chunk) != 8:
                return None
            y, length = struct.unpack("<ii", chunk)
            if y != y0 + k * lines or length <= 0 or off + 8 + length > size:
                return None
        if "oiio:ColorSpace" in attrs:
            have.pop(b"oiio:ColorSpace", None)
        for key, value in attrs.items():
            found = _encoded(key, value)
            if found is None or len(found[0]) > 31:
                return None
            have[found[0]] = found[1:]
        header = _serialised(have)
        shift = len(header) - (end - 8)
        with open(tmp, "wb") as out:
            out.write(head[:8] + header + (offsets + shift).astype("<u8").tobytes())
            out.flush()
            _copy_range(src, out.fileno(), table_end, size - table_end)
        return name
    finally:
        os.close(src)


def copy_frame(source: str, frame: int, target: Path, attrs: dict, compression: str | None) -> bool:
    """Copy a source EXR into ``target`` with new header attributes, pixels untouched: the
    chunks as they are behind a new header (:func:`_copy_chunks`), else through
    OpenImageIO's ``copy_image``.

    Returns False (and leaves nothing) when the fast path cannot be used: another
    ``compression`` is wanted, or OpenImageIO refuses the copy.
    """
    tmp = _temporary(target)
    try:
        copied = _copy_chunks(source, tmp, attrs, compression)
        if copied is False:
            return False
        if copied and is_whole(tmp):  # the last chunk decodes where the new table says
            _finish(tmp, target, copied)
            return True
    finally:
        if tmp.exists():
            tmp.unlink()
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
        ok = out.copy_image(inp)  # a damaged source fails here (its lines: see read_pixels)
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
                compression: str, half: bool, piz_encoder: str = "usdsprite") -> None:
    """Write ``pixels`` (H, W, C) with ``spec``'s windows and channels, atomically; half PIZ
    through usdsprite's encoder (``piz_encoder`` "usdsprite") or OpenEXR's ("openexr")."""
    write_parts([(None, pixels, spec)], target, attrs, compression, half, piz_encoder)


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


def _openexr_header(spec: oiio.ImageSpec, attrs: dict, compression: str) -> dict:
    """The OpenEXR package's header dict for one scanline part, as OpenImageIO would write it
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
        if key in _EXR_NAMES:
            header[_EXR_NAMES[key]] = str(value)
        elif isinstance(value, Rational):
            header[key] = fractions.Fraction(*value)
        elif isinstance(value, Floats):
            header[key] = tuple(float(v) for v in value)
        elif isinstance(value, Matrix33):  # OpenEXR's m33f
            header[key] = np.array(value, np.float32).reshape(3, 3)
        elif isinstance(value, (bool, np.bool_)):
            header[key] = int(value)
        elif isinstance(value, (int, np.integer)):
            header[key] = int(value)
        elif isinstance(value, (float, np.floating)):
            header[key] = float(value)
        else:
            header[key] = str(value)
    return header


def _header_bytes(header: dict, channels: list[str]) -> bytes | None:
    """The header OpenEXR writes for ``header`` (an :func:`_openexr_header` dict) and half
    ``channels``, after the magic number and version: attributes sorted by name, the
    channel list, the closing zero byte. None when a value is of a kind not written here
    (the OpenEXR package then writes the file) or a name is too long for a plain file."""
    import fractions

    import OpenEXR
    names = sorted(n.encode() for n in channels)
    items = {b"channels": (b"chlist", b"".join(n + b"\0" + struct.pack("<iB3xii", 1, 0, 1, 1)
                                               for n in names) + b"\0")}
    for key, value in header.items():
        if isinstance(value, OpenEXR.Storage):
            if value != OpenEXR.scanlineimage:
                return None
            item = b"string", b"scanlineimage"
        elif isinstance(value, OpenEXR.Compression):
            item = b"compression", bytes([int(value)])
        elif isinstance(value, OpenEXR.LineOrder):
            item = b"lineOrder", bytes([int(value)])
        elif isinstance(value, tuple) and len(value) == 2 and all(
                isinstance(v, np.ndarray) and v.dtype == np.int32 and v.shape == (2,) for v in value):
            item = b"box2i", np.concatenate(value).astype("<i4").tobytes()
        elif isinstance(value, np.ndarray) and value.dtype == np.float32 and value.shape == (2,):
            item = b"v2f", value.astype("<f4").tobytes()
        elif isinstance(value, np.ndarray) and value.dtype == np.float32 and value.shape == (3, 3):
            item = b"m33f", value.astype("<f4").tobytes()  # row by row, as OpenEXR writes it
        elif isinstance(value, fractions.Fraction) and -2 ** 31 <= value.numerator < 2 ** 31 \
                and value.denominator < 2 ** 32:
            item = b"rational", struct.pack("<iI", value.numerator, value.denominator)
        elif key == "chromaticities" and isinstance(value, tuple) and len(value) == 8:
            item = b"chromaticities", struct.pack("<8f", *value)
        elif isinstance(value, bool) or not isinstance(value, (str, int, float)):
            return None
        else:
            found = _encoded(key, value)
            if found is None:
                return None
            item = found[1:]
        items[key.encode()] = item
    if any(len(n) > 31 for n in items) or any(len(n) > 31 for n in names):
        return None
    return _serialised(items)


_BUFFERS = threading.local()


def _buffer(name: str, size: int) -> np.ndarray:
    """A byte buffer of ``size`` kept by this thread for its next frame: memory the process
    has touched before, where a fresh 16 MB buffer a frame would be faulted in page by page."""
    have = getattr(_BUFFERS, name, None)
    if have is None or have.size < size:
        have = np.empty(size, np.uint8)
        setattr(_BUFFERS, name, have)
    return have[:size]


def _write_piz(tmp: Path, data: np.ndarray, spec: oiio.ImageSpec, header: dict) -> bool:
    """Half pixels ``data`` (H, W, C) as a PIZ file with :mod:`usdsprite.render.piz`'s
    encoder (the bytes OpenEXR writes, in a third of its time); False when the header
    is not one written here."""
    names = list(spec.channelnames)
    head = _header_bytes(header, names)
    if head is None:
        return False
    from usdsprite.render import piz

    h, w, c = data.shape
    order = np.array(sorted(range(c), key=lambda i: names[i].encode()), np.int64)
    n = -(-h // piz.LINES)
    out = _buffer("out", data.nbytes + 8 * n)
    sizes = np.empty(n, np.int64)
    used = piz.encode_image(data.view(np.uint16), order, spec.y, out, sizes,
                            _buffer("scratch", piz.scratch_bytes(w, c)))
    first = 8 + len(head) + 8 * n
    offsets = first + np.concatenate([[0], np.cumsum(sizes[:-1] + 8)])
    with open(tmp, "wb") as f:
        f.write(_MAGIC + struct.pack("<i", 2) + head + offsets.astype("<u8").tobytes())
        f.write(memoryview(out)[:used])
    return True


def _write_openexr(tmp: Path, pixels: np.ndarray, spec: oiio.ImageSpec, attrs: dict,
                   compression: str, half: bool, target: Path, piz_encoder: str = "usdsprite") -> None:
    """One scanline part through the OpenEXR package (or, for half piz with ``piz_encoder``
    "usdsprite", the same bytes by :func:`_write_piz`), with the header OpenImageIO would write."""
    import OpenEXR

    header = _openexr_header(spec, attrs, compression)
    dtype = np.float16 if half else np.float32
    names = list(spec.channelnames)
    data = pixels.reshape(spec.height, spec.width, len(names))
    if half and compression == "piz" and piz_encoder == "usdsprite" and _write_piz(tmp, np.ascontiguousarray(data, dtype=dtype), spec, header):
        return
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
                attrs: dict, compression: str, half: bool, piz_encoder: str = "usdsprite") -> None:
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
            _write_openexr(tmp, parts[0][1], specs[0], attrs, compression, half, target, piz_encoder)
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
