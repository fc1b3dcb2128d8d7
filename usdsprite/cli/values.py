"""Parsers of option values: each returns the value or raises ``ArgumentTypeError`` with
what was expected."""

from __future__ import annotations

import argparse
import re


def image_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1920x1080, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"image size {text!r} must be positive")
    return w, h


def frame_range(text: str) -> tuple[int, int]:
    try:
        a, _, b = text.partition("-")
        return int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FIRST-LAST such as 0-120, got {text!r}") from None


_FRAME_ITEM = re.compile(r"(-?\d+)(?:-(-?\d+)(?:x(\d+))?)?")


def frame_list(text: str) -> list[int]:
    """Frames as farm managers and ``oiiotool --frames`` give them: ``1001-1100``,
    ``1001-1100x2`` (every second), ``1001,1005,1010-1020``; sorted, each once."""
    frames: set[int] = set()
    for item in text.split(","):
        m = _FRAME_ITEM.fullmatch(item.strip())
        if not m:
            raise argparse.ArgumentTypeError(
                f"expected frames such as 1001-1100, 1001-1100x2 or 1001,1005,1010-1020, got {text!r}")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        step = int(m.group(3) or 1)
        if b < a or step < 1:
            raise argparse.ArgumentTypeError(f"{item.strip()!r}: the last frame comes before the "
                                             "first, or the step is 0")
        if (b - a) // step > 10_000_000:
            raise argparse.ArgumentTypeError(f"{item.strip()!r}: more than 10 million frames")
        frames.update(range(a, b + 1, step))
    return sorted(frames)


def count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return value


def positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return v


def _take(text: str) -> tuple[str, str]:
    """``TAKE:rest`` -> (TAKE, rest); no take -> ("", text)."""
    take, sep, rest = text.rpartition(":")
    return (take, rest) if sep else ("", text)


def pin(text: str) -> tuple:
    """``T=S``, or ``T=TAKE:S`` against a library of takes."""
    try:
        t, s = text.split("=")
        take, s = _take(s)
        return (int(t), int(s)) + ((take,) if take else ())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TARGET=SOURCE frames such as 1001=57, or "
                                         f"1001=TAKE:57 for a take, got {text!r}") from None


def source_range(text: str) -> tuple:
    """``FIRST-LAST``, or ``TAKE:FIRST-LAST`` against a library of takes."""
    take, rest = _take(text)
    try:
        a, _, b = rest.partition("-")
        return (int(a), int(b or a)) + ((take,) if take else ())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FIRST-LAST such as 0-120, or TAKE:0-120 for a "
                                         f"take, got {text!r}") from None


def weight(text: str) -> tuple[str, float]:
    try:
        j, w = text.split("=")
        return j, float(w)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected JOINT=WEIGHT such as l_ankle=0, got {text!r}") from None


def box(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,W,H in pixels such as 600,100,300,800, "
                                         f"got {text!r}") from None
    return x, y, w, h


def key(text: str) -> tuple[int, str]:
    frame, sep, path = text.partition("=")
    try:
        return int(frame), path
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FRAME=FILE such as 120=fix.json, got {text!r}") from None


def compression(text: str) -> str:
    """An EXR compression name (``piz``, ``zip``, ...), the closest one suggested otherwise."""
    from usdsprite.render.exr import unknown_compression
    wrong = unknown_compression(text)
    if wrong:
        raise argparse.ArgumentTypeError(wrong)
    return text
