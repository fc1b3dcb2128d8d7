"""Long clips made from short real ones, with Debian's ffmpeg: played forward and back."""

from __future__ import annotations

import subprocess
from pathlib import Path


def forward_and_back(source: Path, out: Path, period: int, loops: int, frames: int | None = None) -> Path:
    """``source`` (``period // 2`` frames) then the same reversed, repeated ``loops`` times
    more, as 8-bit 4:2:0 H.264 at ``out``, cut at ``frames`` if given: one person keeps
    moving without a cut, for as long as a benchmark needs."""
    graph = ("[0:v]split[a][b];[b]reverse[r];[a][r]concat=n=2:v=1:a=0[p];"
             f"[p]loop=loop={loops}:size={period}:start=0[v]")
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", str(source), "-filter_complex", graph,
                    "-map", "[v]", "-c:v", "libx264", "-preset", "veryfast", "-crf", "18",
                    "-pix_fmt", "yuv420p", *(["-frames:v", str(frames)] if frames else []), str(out)],
                   check=True)
    return out
