"""The retime for compositing: a Nuke script (``.nk``) or a plain ``.chan`` curve.

``.nk``: a Read of the source footage into a TimeWarp whose ``lookup`` curve is the remap,
so the compositor pastes the two nodes and the TimeWarp shows, at every target frame, the
source frame the EXRs show. The curve is keyed on the segments the OTIO export cuts
(:func:`usdsprite.formats.timeline.segments`): a linear (``L``) key at each end of a play or
of a whole-number rate, one constant (``K``) key for a hold, and for a fractional rate (each
frame twice, 5:4) a constant key wherever the frame changes, so every target frame's value is
a whole frame number whatever Nuke's filter does between frames.
From a library of takes: a Read and a TimeWarp per take (keyed on that take's frames), and a
Switch whose ``which`` curve is the take of every target frame (input ``k`` is take ``k``,
as each TimeWarp's label says).
``.chan``: one ``frame value`` line per target frame, for Nuke's *Import chan file* or any
other package.

Frame numbers: an image sequence's frames keep their own numbers in Nuke, as in usdsprite.
A movie's frames are numbered from 1 in Nuke, and from 0 (decode order) in usdsprite unless
the footage was tracked with ``--first-frame``; the curve's values are in Nuke's numbering
(source frame minus the footage's first frame, plus 1), and ``--first-frame`` of ``export
nuke`` renumbers the target frames on the curve's x axis.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from usdsprite.core.footage import Footage
from usdsprite.errors import OutputError
from usdsprite.io.atomic import atomic_output
from usdsprite.formats.media import is_sequence_pattern

KEY = re.compile(r"([KL])\s+x(-?\d+)\s+(-?\d+(?:\.\d+)?)")


def lookup(remap, footage, first_frame: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(x: target frames, y: the Read's frame numbers) of the TimeWarp curve; ``footage``: one
    :class:`Footage`, or each take's (each frame numbered in its own take's Read)."""
    x = np.asarray(remap.target_frames, dtype=np.int64)
    if first_frame is not None:
        x = x - x[0] + int(first_frame)
    y = np.asarray(remap.source_frames, dtype=np.int64).copy()
    footage = [footage] if isinstance(footage, Footage) else list(footage)
    takes = getattr(remap, "source_takes", None)
    takes = np.zeros(len(y), np.int64) if takes is None else np.asarray(takes)
    for k, f in enumerate(footage):
        if not is_sequence_pattern(f.path):
            y[takes == k] += 1 - f.frame_range[0]  # Nuke numbers a movie's frames from 1
    return x, y


def _read_node(footage: Footage, name: str) -> str:
    seq = is_sequence_pattern(footage.path)
    first, last = footage.frame_range
    read_first, read_last = (first, last) if seq else (1, last - first + 1)
    path = _nuke_path(str(Path(footage.path).resolve()))  # pasted into any script
    w, h = footage.resolution
    return ("Read {\n inputs 0\n"
            f" file \"{path}\"\n"
            f" format \"{w} {h} 0 0 {w} {h} 1 \"\n"
            f" first {read_first}\n last {read_last}\n"
            f" origfirst {read_first}\n origlast {read_last}\n origset true\n"
            f" name {name}\n}}\n")


def _curve(x, y) -> str:
    """One constant key per frame."""
    return _keyed([("K", a, b) for a, b in zip(x, y)])


def _keyed(keys) -> str:
    return "{{curve " + " ".join(f"{how} x{a} {b}" for how, a, b in keys) + "}}"


def _segment_keys(x, y, takes, count: int) -> list[list[tuple[str, int, int]]]:
    """Per take, the lookup keys of its frames: (interpolation, target frame, Read frame).
    ``y`` is in each take's Read numbering, one offset from its source frames, so its
    segments are theirs."""
    from usdsprite.formats.timeline import shown, take_segments
    out = [[] for _ in range(count)]
    t = 0
    for k, first, length, speed in take_segments(y, takes):
        xs, ys = x[t:t + length], shown(first, length, speed)
        if speed == 0:
            out[k].append(("K", int(xs[0]), ys[0]))
        elif speed.denominator == 1:
            out[k] += [("L", int(xs[j]), ys[j]) for j in sorted({0, length - 1})]
        else:
            out[k] += [("K", int(xs[j]), ys[j]) for j in range(length) if j == 0 or ys[j] != ys[j - 1]]
        t += length
    return out


def curve_values(curve: str, frames) -> list[float]:
    """A curve written here evaluated at ``frames`` as Nuke does: constant after a ``K`` key,
    linear from an ``L`` key to the next, constant before the first key and after the last."""
    keys = sorted((int(a), float(b), how) for how, a, b in KEY.findall(curve))
    xs = [k[0] for k in keys]
    out = []
    for f in frames:
        i = max(np.searchsorted(xs, f, side="right") - 1, 0)
        x0, y0, how = keys[i]
        if how == "L" and i + 1 < len(keys) and f > x0:
            x1, y1, _ = keys[i + 1]
            y0 += (y1 - y0) * (f - x0) / (x1 - x0)
        out.append(y0)
    return out


def _nuke_path(path: str) -> str:
    """Nuke's own frame token: ``%04d`` for ``####``, ``$F4`` and the like."""
    def pad(m):
        token = m.group(0)
        n = len(token) if token[0] in "#@" else int(re.sub(r"\D", "", token) or 1)
        return f"%0{n}d"
    return re.sub(r"#+|@+|\$F\d*", pad, path).replace("\\", "/")


def placement_curves(remap, footage: list, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translate x, translate y, scale) per target frame of a Nuke Transform (centre 0 0)
    after a Reformat to the target's image (resize none, anchored bottom left) that does
    what the remap's placement does: Nuke's y points up and its pixel centres are at +0.5,
    the placement's (OpenCV's) y down with centres at whole numbers."""
    m = np.asarray(remap.placement, dtype=np.float64)
    s, dx, dy = m[:, 0, 0], m[:, 0, 2], m[:, 1, 2]
    h_target = remap.target_image_size[1]
    heights = np.array([f.resolution[1] for f in footage], dtype=np.float64)
    h_source = heights[np.asarray(remap.source_takes, dtype=np.int64)]
    return dx + 0.5 * (1 - s), h_target - s * h_source - dy + 0.5 * (s - 1), s


def _placement_nodes(remap, footage: list, x, place: str) -> str:
    if getattr(remap, "placement", None) is None or not getattr(remap, "target_image_size", None):
        return ""
    tx, ty, s = placement_curves(remap, footage, x)
    w, h = remap.target_image_size
    r = lambda v: [f"{a:.4f}" for a in v]  # noqa: E731  (never an exponent: Nuke and KEY read plain decimals)
    return ("Reformat {\n type \"to box\"\n box_width " f"{w}\n box_height {h}\n box_fixed true\n"
            " resize none\n center false\n black_outside true\n name usdsprite_target_format\n"
            f" disable {'false' if place == 'target' else 'true'}\n}}\n"
            f"Transform {{\n translate {{{_curve(x.tolist(), r(tx))[1:-1]} {_curve(x.tolist(), r(ty))[1:-1]}}}\n"
            f" scale {_curve(x.tolist(), r(s))}\n center {{0 0}}\n filter cubic\n"
            " name usdsprite_place\n label \"the sprite where the target is (render --place target)\"\n"
            f" disable {'false' if place == 'target' else 'true'}\n}}\n")


def write_nuke(remap, footage, out_path, fmt: str = "nk", first_frame: int | None = None,
               place: str = "source") -> int:
    """Write the TimeWarp script (``nk``) or the curve alone (``chan``), atomically;
    ``footage``: one :class:`Footage` or each take's. The script ends in the remap's
    placement (a Reformat to the target's image and a Transform keyed per frame), enabled
    with ``place`` ``target`` as ``render --place target`` renders it. Returns the number of
    retime keys (lines of a ``.chan``)."""
    out_path = Path(out_path)
    footage = [footage] if isinstance(footage, Footage) else list(footage)
    x, y = lookup(remap, footage, first_frame)
    takes = getattr(remap, "takes", ()) or ()
    if fmt == "chan":
        if len(set(np.asarray(getattr(remap, "source_takes", [0])).tolist())) > 1:
            raise OutputError("a .chan curve holds frame numbers only, and this remap shows frames "
                              "of several takes: export .nk (a Read per take and a Switch)",
                              path=out_path)
        text = "".join(f"{a} {b}\n" for a, b in zip(x.tolist(), y.tolist()))
    elif fmt == "nk":
        text = ("# usdsprite retime: paste into Nuke. At every target frame it shows the source\n"
                f"# frame the EXR sequence shows ({remap.path.name}).\n")
        which = np.zeros(len(x), np.int64) if len(takes) <= 1 else np.asarray(remap.source_takes)
        keys = _segment_keys(x, y, which, max(len(takes), 1))
        for k in set(which.tolist()):  # a last key on the last frame: the script's frame range
            if keys[k][-1][1] != x[-1]:
                keys[k].append(("K", int(x[-1]), keys[k][-1][2]))
        if len(takes) <= 1:
            text += _read_node(footage[0], "usdsprite_source") + (
                f"TimeWarp {{\n lookup {_keyed(keys[0])}\n time_map \"\"\n filter none\n"
                f" name usdsprite_retime\n label \"{remap.path.name}\"\n}}\n")
        else:
            for k, take in enumerate(takes):  # a Read and a TimeWarp per take, keyed on its frames
                mine = keys[k] or [("K", int(x[0]), footage[k].frame_range[0])]
                text += _read_node(footage[k], f"usdsprite_take_{take.name}") + (
                    f"TimeWarp {{\n lookup {_keyed(mine)}\n time_map \"\"\n"
                    f" filter none\n name usdsprite_retime_{take.name}\n"
                    f" label \"take {take.name}: Switch input {k}\"\n}}\nset usdsprite_take{k} [stack 0]\n")
            # the Switch takes its inputs off the stack, input 0 from the top: pushed last
            text += "".join(f"push $usdsprite_take{k}\n" for k in reversed(range(len(takes))))
            change = [j for j in range(len(x)) if j in (0, len(x) - 1) or which[j] != which[j - 1]]
            text += (f"Switch {{\n inputs {len(takes)}\n which {_curve(x[change].tolist(), which[change].tolist())}\n"
                     f" name usdsprite_takes\n label \"{remap.path.name}: the take of each frame\"\n}}\n")
        text += _placement_nodes(remap, footage, x, place)
    else:
        raise OutputError(f"unknown Nuke format {fmt!r}; use nk or chan", path=out_path)
    with atomic_output(out_path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return len(x) if fmt == "chan" else sum(map(len, keys))


def read_placement(path) -> tuple[list[float], list[float], list[float], bool]:
    """The Transform's translate x, translate y and scale keys of a ``.nk`` written here, and
    whether it is enabled."""
    text = Path(path).read_text(encoding="utf-8")
    node = re.search(r"Transform \{(.*?)\n\}", text, re.S).group(1)
    tx, ty = re.search(r"translate \{\{curve ([^}]*)\} \{curve ([^}]*)\}\}", node).groups()
    scale = re.search(r"scale \{\{curve ([^}]*)\}\}", node).group(1)
    keys = lambda c: [float(b) for _, _, b in KEY.findall(c)]  # noqa: E731
    return keys(tx), keys(ty), keys(scale), "disable false" in node


def read_retime(path) -> tuple[list[int], list[int], list[float]]:
    """(target frames, take index, the take's Read frame) of a ``.nk`` written here, at every
    frame from its first key to its last: the Switch's curve picks the take, that take's
    TimeWarp the frame."""
    text = Path(path).read_text(encoding="utf-8")
    switch = re.search(r"Switch \{[^}]*?which \{\{curve ([^}]*)\}\}", text, re.S)
    curves = re.findall(r"lookup \{\{curve ([^}]*)\}\}", text)
    if switch is None:
        x, y = read_lookup(path)
        return x, [0] * len(x), y
    x = _frames(switch.group(1))
    which = [int(v) for v in curve_values(switch.group(1), x)]
    values = [curve_values(c, x) for c in curves]
    return x, which, [values[k][j] for j, k in enumerate(which)]


def _frames(curve: str) -> list[int]:
    xs = [int(a) for _, a, _ in KEY.findall(curve)]
    return list(range(min(xs), max(xs) + 1))


def read_lookup(path) -> tuple[list[int], list[float]]:
    """The TimeWarp's value at every frame from its first key to its last, from a ``.nk``
    written here, or the lines of a ``.chan``."""
    text = Path(path).read_text(encoding="utf-8")
    if Path(path).suffix == ".chan":
        rows = [line.split() for line in text.splitlines() if line.strip()]
        return [int(float(a)) for a, _ in rows], [float(b) for _, b in rows]
    curve = re.search(r"lookup \{\{curve ([^}]*)\}\}", text)
    if curve is None:
        return [], []
    x = _frames(curve.group(1))
    return x, curve_values(curve.group(1), x)
