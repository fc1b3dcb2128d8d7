"""``usdsprite report``: what a supervisor looks at instead of reading numbers.

One self-contained HTML page (every image inline, no CDN, works offline): the
chosen source frame against the target frame with the source movements as bands
(after the articulated video sprites paper's figures 2 and 3), the per-frame cost,
a contact sheet pairing target skeletons with the chosen source frames with their
skeletons drawn over them, the counts of jumps, freezes and stutters, and the
settings. ``--png`` writes the same as one image; ``--movie`` a preview with the
target skeleton beside the assembled frames.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import cv2
import numpy as np

import usdsprite
from usdsprite.errors import InputError, OutputError
from usdsprite.formats.files import atomic_output
from usdsprite.match.stats import remap_stats

BG = (30, 30, 30)
FG = (220, 220, 220)


def _to_8bit(pixels: np.ndarray, space: str) -> np.ndarray:
    """BGR uint8 for the page: ``pixels`` in colour space ``space`` shown as sRGB (OCIO)."""
    from usdsprite.formats import colour
    if pixels.shape[2] < 3:
        pixels = np.repeat(pixels[..., :1], 3, axis=2)
    srgb = colour.convert(np.nan_to_num(pixels[..., :3].astype(np.float32)), space, "srgb_rec709_scene")
    return cv2.cvtColor((np.clip(srgb, 0, 1) * 255 + 0.5).astype(np.uint8), cv2.COLOR_RGB2BGR)


def _draw_skeleton(img, pos, limbs, scale=1.0, offset=(0, 0), colour=(80, 220, 80)):
    for a, b in limbs:
        if np.isfinite(pos[[a, b]]).all():
            pa = tuple(np.rint(pos[a] * scale + offset).astype(int))
            pb = tuple(np.rint(pos[b] * scale + offset).astype(int))
            cv2.line(img, pa, pb, colour, max(1, int(2 * scale + 0.5)), cv2.LINE_AA)
    return img


def plot_remap(target_frames, source_frames, segments, size=(900, 360)) -> np.ndarray:
    """Chosen source frame (y) per target frame (x), the source movements as bands."""
    w, h = size
    img = np.full((h, w, 3), BG, np.uint8)
    ml, mr, mt, mb = 60, 10, 10, 30
    t0, t1 = int(target_frames[0]), int(target_frames[-1])
    s0 = int(min(source_frames.min(), segments.min() if len(segments) else source_frames.min()))
    s1 = int(max(source_frames.max(), segments.max() if len(segments) else source_frames.max()))
    X = lambda t: ml + (t - t0) / max(t1 - t0, 1) * (w - ml - mr)  # noqa: E731
    Y = lambda s: h - mb - (s - s0) / max(s1 - s0, 1) * (h - mt - mb)  # noqa: E731
    for k, (a, b) in enumerate(segments):
        shade = (55, 55, 70) if k % 2 else (45, 60, 50)
        cv2.rectangle(img, (ml, int(Y(b))), (w - mr, int(Y(a))), shade, -1)
    pts = np.stack([[X(t), Y(s)] for t, s in zip(target_frames, source_frames)]).astype(np.int32)
    cv2.polylines(img, [pts], False, (80, 200, 255), 2, cv2.LINE_AA)
    cv2.rectangle(img, (ml, mt), (w - mr, h - mb), FG, 1)
    for label, (x, y) in ((f"{t0}", (ml, h - 10)), (f"{t1}", (w - mr - 40, h - 10)),
                          (f"{s0}", (5, h - mb)), (f"{s1}", (5, mt + 12))):
        cv2.putText(img, label, (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, FG, 1, cv2.LINE_AA)
    cv2.putText(img, "target frame", (w // 2 - 40, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, FG, 1)
    cv2.putText(img, "source", (5, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.45, FG, 1)
    return img


def plot_cost(target_frames, cost, size=(900, 200)) -> np.ndarray:
    w, h = size
    img = np.full((h, w, 3), BG, np.uint8)
    ml, mr, mt, mb = 60, 10, 10, 25
    c = np.nan_to_num(np.asarray(cost, dtype=np.float64))
    top = max(float(np.percentile(c, 99)) if len(c) else 1.0, 1e-6)
    pts = np.stack([[ml + i / max(len(c) - 1, 1) * (w - ml - mr),
                     h - mb - min(v / top, 1) * (h - mt - mb)] for i, v in enumerate(c)]).astype(np.int32)
    cv2.polylines(img, [pts], False, (120, 180, 255), 1, cv2.LINE_AA)
    cv2.rectangle(img, (ml, mt), (w - mr, h - mb), FG, 1)
    cv2.putText(img, f"cost (top {top:.3g})", (ml + 5, mt + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, FG, 1)
    return img


def _png(img: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", img)
    return data.tobytes()


class _Report:
    def __init__(self, remap_path):
        from usdsprite.formats.footage import open_footage
        from usdsprite.formats.remap import read_remap_stage
        from usdsprite.formats.usdskel import read_skeleton_stage
        from usdsprite.render import _Sources

        self.remap = read_remap_stage(remap_path)
        self.source, footage = read_skeleton_stage(self.remap.source)
        if self.remap.target is None:
            raise InputError("the remap names no target stage", path=remap_path)
        self.target, _ = read_skeleton_stage(self.remap.target)
        self.sources = None
        if footage is not None:
            self.sources = _Sources(open_footage(footage.path, footage.frame_range[0], footage.fps),
                                    footage.color_space or None)
        self.index = {int(f): i for i, f in enumerate(self.source.frames)}
        self.tindex = {int(f): i for i, f in enumerate(self.target.frames)}

    def frame_image(self, s: int) -> np.ndarray:
        if self.sources is None:
            w, h = self.source.image_size
            return np.zeros((h, w, 3), np.uint8)
        pixels, _, space = self.sources.pixels(s)
        return _to_8bit(pixels, space)

    def pair(self, t: int, s: int, height: int = 180) -> np.ndarray:
        """Target skeleton (left) beside the chosen source frame with its skeleton (right)."""
        src = self.frame_image(s)
        scale = height / src.shape[0]
        right = cv2.resize(src, (max(1, int(src.shape[1] * scale)), height))
        _draw_skeleton(right, self.source.positions[self.index[s]], self.source.topology.limbs, scale)
        tw, th = self.target.image_size
        tscale = height / th
        left = np.full((height, max(1, int(tw * tscale)), 3), BG, np.uint8)
        _draw_skeleton(left, self.target.positions[self.tindex[t]], self.target.topology.limbs,
                       tscale, colour=(255, 180, 80))
        out = np.concatenate([left, right], axis=1)
        cv2.putText(out, f"target {t} / source {s}", (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, FG, 1)
        return out

    def contact_sheet(self, n: int = 12, columns: int = 3) -> np.ndarray:
        k = np.unique(np.linspace(0, len(self.remap.target_frames) - 1, n).round().astype(int))
        tiles = [self.pair(int(self.remap.target_frames[i]), int(self.remap.source_frames[i])) for i in k]
        w = max(t.shape[1] for t in tiles)
        tiles = [np.pad(t, ((0, 0), (0, w - t.shape[1]), (0, 0))) for t in tiles]
        while len(tiles) % columns:
            tiles.append(np.zeros_like(tiles[0]))
        rows = [np.concatenate(tiles[r:r + columns], axis=1) for r in range(0, len(tiles), columns)]
        return np.concatenate(rows, axis=0)


def build_report(remap_path, out_html, png=None, movie=None, thumbnails: int = 12) -> dict:
    """Write the HTML report (and optionally a PNG of it and a preview movie)."""
    rep = _Report(remap_path)
    r = rep.remap
    settings = r.settings
    stats = remap_stats(np.array([rep.index[int(s)] for s in r.source_frames]), rep.source.frames,
                        int(settings.get("max_skip", 3)), int(settings.get("stutter_window", 10)))
    plot = plot_remap(r.target_frames, r.source_frames, r.segments)
    cost = plot_cost(r.target_frames, r.cost)
    sheet = rep.contact_sheet(thumbnails)
    uri = lambda img: "data:image/png;base64," + base64.b64encode(_png(img)).decode()  # noqa: E731
    rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(json.dumps(v))}</td></tr>"
                   for k, v in sorted(settings.items()))
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>usdsprite report: {html.escape(r.path.name)}</title>
<style>body{{font:14px system-ui,sans-serif;background:#1e1e1e;color:#ddd;margin:20px}}
img{{max-width:100%;display:block;margin:8px 0}} table{{border-collapse:collapse}}
td{{border:1px solid #444;padding:2px 8px}} .n{{font-size:22px;font-weight:bold}}</style></head>
<body>
<h1>{html.escape(r.path.name)}</h1>
<p>source {html.escape(str(r.source))} &rarr; target {html.escape(str(r.target))};
{len(r.target_frames)} target frames ({int(r.target_frames[0])}-{int(r.target_frames[-1])}),
{len(set(r.source_frames.tolist()))} source frames used; usdsprite {usdsprite.__version__}</p>
<div id="counts"><span class="n" id="jumps">{stats['jumps']}</span> jumps &nbsp;
<span class="n" id="freeze">{stats['longest_freeze']}</span> longest freeze &nbsp;
<span class="n" id="stutters">{stats['stutters']}</span> stutters</div>
<h2>Chosen source frame per target frame</h2>
<p>Bands: the source's movements. A straight rising line plays on; a step is a jump.</p>
<img id="plot" alt="source frame per target frame" src="{uri(plot)}">
<h2>Cost per frame</h2><img id="cost" alt="cost per frame" src="{uri(cost)}">
<h2>Contact sheet</h2><p>Target skeleton, then the chosen source frame with its skeleton.</p>
<img id="sheet" alt="contact sheet" src="{uri(sheet)}">
<h2>Settings</h2><table id="settings">{rows}</table>
</body></html>
"""
    out_html = Path(out_html)
    with atomic_output(out_html) as tmp:
        tmp.write_text(page, encoding="utf-8")
    written = {"html": out_html}
    if png:
        w = max(plot.shape[1], sheet.shape[1])
        pad = lambda im: np.pad(im, ((0, 0), (0, w - im.shape[1]), (0, 0)))  # noqa: E731
        with atomic_output(Path(png)) as tmp:
            if not cv2.imwrite(str(tmp), np.concatenate([pad(plot), pad(cost), pad(sheet)], axis=0)):
                raise OutputError("cannot write the PNG", path=png)
        written["png"] = Path(png)
    if movie:
        written["movie"] = _movie(rep, Path(movie))
    return written


def _movie(rep: _Report, path: Path, height: int = 360) -> Path:
    """The target skeleton beside the assembled frames, at the target's rate (MPEG-4 part 2)."""
    first = rep.pair(int(rep.remap.target_frames[0]), int(rep.remap.source_frames[0]), height)
    size = (first.shape[1] // 2 * 2, first.shape[0] // 2 * 2)
    with atomic_output(path) as tmp:
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), rep.remap.fps, size)
        if not vw.isOpened():
            raise OutputError("cannot write the movie", path=path)
        for t, s in zip(rep.remap.target_frames.tolist(), rep.remap.source_frames.tolist()):
            vw.write(cv2.resize(rep.pair(t, s, height), size))
        vw.release()
    return path
