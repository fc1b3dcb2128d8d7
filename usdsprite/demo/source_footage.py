"""The demo's source footage, made from the CMU motion capture in ``mocap/`` beside this file.

A textured figure performing 01_01 (jumps, a turn, walking), seen three-quarter by a camera
that follows it across the floor, 1280x720, in colour (a cool background, a warm figure), as
a PNG sequence, plus the figure's joints on the first frame
(``init.json``) for ``usdsprite track``. Reproducible: the same files every run.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def make(out: Path, frames: int = 240, first: int = 1) -> tuple[str, Path]:
    """Write the footage into ``out/footage/`` and its first frame's joints to
    ``out/init.json``; returns the footage's frame pattern and the joints' file."""
    from usdsprite.core.skeleton import HUMAN15
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.core.rigs import joints15
    from usdsprite.synthetic import colourise, render, write_png_sequence

    pts = joints15(read_bvh(HERE / "mocap" / "01_01.bvh").resampled(30))[1:frames + 1]
    # a camera that follows the performer across the floor: the figure fills the frame
    travel = pts.mean(axis=1, keepdims=True)
    kernel = np.ones(31) / 31
    for axis in (0, 2):
        smooth = np.convolve(np.pad(travel[:, 0, axis], 15, mode="edge"), kernel, mode="valid")
        pts[..., axis] -= smooth[:, None]
    images, truth, _, masks = render(pts, size=(1280, 720), azimuth=35.0, seed=7)
    pattern = write_png_sequence(colourise(images, masks), out / "footage", first)
    init = out / "init.json"
    init.write_text(json.dumps({"frame": first, "joints": {
        n: [round(float(x), 3), round(float(y), 3)] for n, (x, y) in zip(HUMAN15.names, truth[0])}}))
    return pattern, init
