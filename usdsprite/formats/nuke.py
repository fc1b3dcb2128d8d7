"""The retime for compositing: a Nuke script (``.nk``) or a plain ``.chan`` curve.

``.nk``: a Read of the source footage into a TimeWarp whose ``lookup`` curve is the remap,
one key per target frame with constant interpolation (``K``), so the compositor pastes the
two nodes and the TimeWarp shows, at every target frame, the source frame the EXRs show.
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

KEY = re.compile(r"K\s+x(-?\d+)\s+(-?\d+(?:\.\d+)?)")


def lookup(remap, footage: Footage, first_frame: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(x: target frames, y: the Read's frame numbers) of the TimeWarp curve."""
    x = np.asarray(remap.target_frames, dtype=np.int64)
    if first_frame is not None:
        x = x - x[0] + int(first_frame)
    y = np.asarray(remap.source_frames, dtype=np.int64)
    if not is_sequence_pattern(footage.path):
        y = y - footage.frame_range[0] + 1  # Nuke numbers a movie's frames from 1
    return x, y


def _nuke_path(path: str) -> str:
    """Nuke's own frame token: ``%04d`` for ``####``, ``$F4`` and the like."""
    def pad(m):
        token = m.group(0)
        n = len(token) if token[0] in "#@" else int(re.sub(r"\D", "", token) or 1)
        return f"%0{n}d"
    return re.sub(r"#+|@+|\$F\d*", pad, path).replace("\\", "/")


def write_nuke(remap, footage: Footage, out_path, fmt: str = "nk", first_frame: int | None = None) -> Path:
    """Write the TimeWarp script (``nk``) or the curve alone (``chan``), atomically."""
    out_path = Path(out_path)
    x, y = lookup(remap, footage, first_frame)
    if fmt == "chan":
        text = "".join(f"{a} {b}\n" for a, b in zip(x.tolist(), y.tolist()))
    elif fmt == "nk":
        seq = is_sequence_pattern(footage.path)
        first, last = footage.frame_range
        read_first, read_last = (first, last) if seq else (1, last - first + 1)
        path = _nuke_path(str(Path(footage.path).resolve()))  # pasted into any script
        keys = " ".join(f"K x{a} {b}" for a, b in zip(x.tolist(), y.tolist()))
        w, h = footage.resolution
        text = (
            "# usdsprite retime: paste into Nuke. The TimeWarp shows, at every target frame,\n"
            f"# the source frame the EXR sequence shows ({remap.path.name}).\n"
            "Read {\n"
            " inputs 0\n"
            f" file \"{path}\"\n"
            f" format \"{w} {h} 0 0 {w} {h} 1 \"\n"
            f" first {read_first}\n last {read_last}\n"
            f" origfirst {read_first}\n origlast {read_last}\n origset true\n"
            " name usdsprite_source\n"
            "}\n"
            "TimeWarp {\n"
            f" lookup {{{{curve {keys}}}}}\n"
            " time_map \"\"\n"
            " filter none\n"
            " name usdsprite_retime\n"
            f" label \"{remap.path.name}\"\n"
            "}\n")
    else:
        raise OutputError(f"unknown Nuke format {fmt!r}; use nk or chan", path=out_path)
    with atomic_output(out_path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out_path


def read_lookup(path) -> tuple[list[int], list[float]]:
    """The TimeWarp's keys from a ``.nk`` written here, or the lines of a ``.chan``."""
    text = Path(path).read_text(encoding="utf-8")
    if Path(path).suffix == ".chan":
        rows = [line.split() for line in text.splitlines() if line.strip()]
        return [int(float(a)) for a, _ in rows], [float(b) for _, b in rows]
    curve = re.search(r"lookup \{\{curve ([^}]*)\}\}", text)
    keys = KEY.findall(curve.group(1)) if curve else []
    return [int(a) for a, _ in keys], [float(b) for _, b in keys]
