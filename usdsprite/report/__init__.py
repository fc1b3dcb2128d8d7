"""``usdsprite report``: what a supervisor looks at to approve a remap, or to choose between two.

One self-contained HTML page (every image inline, no CDN, works offline; links relative to
the page):

- at the top, the warnings ``match`` printed (:mod:`usdsprite.match.review`: few source
  frames used, frames bridged by the time model, stretches above the peak threshold, a high
  share of tracker flags among the frames used), then the counts;
- the chosen source frame per target frame over the whole source range, the source's
  movements as numbered bands (after the articulated video sprites paper's figures 2 and
  3), the tracker's flags as a red strip on the source axis; under it the pose cost with
  the peak threshold; the worst stretches shaded and the jumps marked on both;
- tiles cropped to the figure (from the source skeleton's box): at the peak of every worst
  stretch, before and after every jump, and evenly over the shot. Each is the target
  skeleton alone, then the chosen source frame with its skeleton (flagged joints circled
  red) and the target skeleton laid over it (aligned by centre and size, not rotated: the
  matcher compares directions on screen, so a difference in direction shows);
- with ``exr=``, a strip of the rendered frames through the OCIO config's default display
  and view; with ``movie=``, the preview (``.webm`` plays in the page, ``.mp4`` is linked);
- the settings.

``report A.usda B.usda`` compares two remaps of one target: both picks and both costs on
the same plots, the counts and warnings side by side, the settings with the differences
marked, and the frames where the two differ most.
"""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path

import cv2
import numpy as np

import usdsprite
from usdsprite.core.skeleton import format_ranges, level_of, shared_level
from usdsprite.errors import InputError, OutputError
from usdsprite.io.atomic import atomic_output, output_folder
from usdsprite.io.capture import captured_output
from usdsprite.match.review import advise, pick_degrees
from usdsprite.report.plots import BG, FG, plot_cost, plot_remap, text
from usdsprite.report.sheet import ADVICE, WARN, Sheet

TILE_HEIGHT = 260
TILE_ASPECT = 0.75    # width / height of each half of a tile
MOST_JUMPS = 100      # jumps shown as tiles (every one is in the table)
MOST_STRETCHES = 100  # stretches shown with a tile at their peak (every one is in the table)
OVERVIEW = 8
EXR_THUMBNAILS = 8
EXR_HEIGHT = 240
PNG_TILES = 12        # worst-stretch tiles in the PNG (jump pairs: half as many)
SOURCE_COLOUR = (80, 220, 80)
TARGET_COLOUR = (255, 90, 230)  # BGR magenta: apart from skin, foliage and the green source


def to_8bit(pixels: np.ndarray, space: str) -> np.ndarray:
    """BGR uint8 for the page: ``pixels`` in colour space ``space`` shown as sRGB (OCIO)."""
    from usdsprite.formats import colour
    if pixels.shape[2] < 3:
        pixels = np.repeat(pixels[..., :1], 3, axis=2)
    srgb = colour.convert(np.nan_to_num(pixels[..., :3].astype(np.float32)), space, "srgb_rec709_scene")
    return cv2.cvtColor((np.clip(srgb, 0, 1) * 255 + 0.5).astype(np.uint8), cv2.COLOR_RGB2BGR)


def _png(img: np.ndarray) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


def _uri(img: np.ndarray) -> str:
    return "data:image/png;base64," + base64.b64encode(_png(img)).decode()


def _jpeg_uri(img: np.ndarray) -> str:
    """Photographic tiles as JPEG: a fifth of the PNG's size, so a page with every jump loads."""
    data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 88])[1].tobytes()
    return "data:image/jpeg;base64," + base64.b64encode(data).decode()


def _box(pos: np.ndarray):
    ok = np.isfinite(pos).all(axis=1)
    if not ok.any():
        return None
    lo, hi = pos[ok].min(axis=0), pos[ok].max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _window(box, image_size):
    """``(x0, y0, w, h)``: a crop of aspect TILE_ASPECT around ``box`` with a margin."""
    if box is None:
        w, h = image_size
        return 0.0, 0.0, float(w), float(h)
    w, h = image_size  # a joint tracked far off the image makes no crop of the sky
    x0, y0 = max(box[0], -0.5 * w), max(box[1], -0.5 * h)
    x1, y1 = min(box[2], 1.5 * w), min(box[3], 1.5 * h)
    if x1 <= x0 or y1 <= y0:
        return 0.0, 0.0, float(w), float(h)
    h = max(y1 - y0, (x1 - x0) / TILE_ASPECT, 32.0) * 1.3
    w = h * TILE_ASPECT
    return (x0 + x1) / 2 - w / 2, (y0 + y1) / 2 - h / 2, w, h


def _crop(img: np.ndarray, window, size) -> tuple[np.ndarray, float, tuple[float, float]]:
    """The window of ``img`` resized to ``size``; and the scale and offset taking image
    coordinates into the crop's."""
    x0, y0, w, h = window
    xi, yi, wi, hi = int(np.floor(x0)), int(np.floor(y0)), int(np.ceil(w)), int(np.ceil(h))
    H, W = img.shape[:2]
    pad = max(0, -xi, -yi, xi + wi - W, yi + hi - H)
    if pad:
        img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=BG)
    part = img[yi + pad:yi + pad + hi, xi + pad:xi + pad + wi]
    scale = size[1] / hi
    out = cv2.resize(part, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    return out, scale, (-xi * scale, -yi * scale)


def _draw_skeleton(img, pos, limbs, scale=1.0, offset=(0, 0), colour=SOURCE_COLOUR, width=2):
    for a, b in limbs:
        if np.isfinite(pos[[a, b]]).all():
            pa = tuple(np.rint(pos[a] * scale + offset).astype(int))
            pb = tuple(np.rint(pos[b] * scale + offset).astype(int))
            cv2.line(img, pa, pb, colour, width, cv2.LINE_AA)
    return img


def _aligned(moving: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """``moving`` shifted and scaled onto ``fixed`` (over the joints both have), not rotated."""
    ok = np.isfinite(moving).all(axis=1) & np.isfinite(fixed).all(axis=1)
    if ok.sum() < 2:
        return np.full_like(moving, np.nan)
    cm, cf = moving[ok].mean(axis=0), fixed[ok].mean(axis=0)
    sm = np.sqrt(((moving[ok] - cm) ** 2).sum())
    sf = np.sqrt(((fixed[ok] - cf) ** 2).sum())
    return (moving - cm) * (sf / max(sm, 1e-9)) + cf


class _Remap:
    """One remap with what its report shows: both skeletons, each take's footage, the review.

    The source is the remap's takes as one :class:`~usdsprite.match.takes.Library`: picks
    (:attr:`picks`) are positions in its sequence, and the plots draw the library's frame
    numbers (:attr:`lib_frames`) with each take's band named."""

    def __init__(self, remap_path):
        from usdsprite.formats.media import open_footage
        from usdsprite.formats.remap import read_remap_stage, review_of
        from usdsprite.formats.usdskel import read_skeleton_stage
        from usdsprite.render import _Sources

        self.remap = r = read_remap_stage(remap_path)
        if r.target is None:
            raise InputError("the remap names no target stage", path=remap_path)
        self.takes, self.lib, self.picks, self.review = review_of(r)
        self.source = self.lib.sequence
        self.lib_frames = self.source.frames[self.picks]
        self.target, _ = read_skeleton_stage(r.target)
        #: per target frame, the pick's mean on-screen limb-angle error (degrees), or None
        self.degrees = pick_degrees(self.source, self.picks, self.target, r.target_frames)
        self.advice = advise(self.review, r.target_frames, self.picks, self.source, self.target,
                             self.lib.name_of, self.degrees)
        self.sources = [None if t.footage is None else
                        _Sources(open_footage(t.footage.path, t.footage.frame_range[0], t.footage.fps),
                                 t.footage.color_space or None) for t in self.takes]
        self.tindex = {int(f): i for i, f in enumerate(self.target.frames)}
        #: the target at the source's level of detail, to lay over the source (None: not one skeleton)
        shared = shared_level(self.target.topology, self.source.topology)
        self.target_over = (self.target.on(self.source.topology)
                            if self.target.topology == self.source.topology
                            or (shared and shared == level_of(self.source.topology)) else None)
        self.place = "source"

    def placed(self, place: str) -> None:
        """Show every frame as ``render --place`` ``place`` renders it: ``target`` moves each
        chosen frame onto the target's image by the remap's placement."""
        if place == "target" and (self.remap.placement is None or not self.remap.target_image_size):
            raise InputError("the remap records no placement (written by an older usdsprite): "
                             "match again to show the sprite where the target is",
                             path=self.remap.path)
        self.place = place

    def _moved(self, i: int, pos: np.ndarray) -> np.ndarray:
        """Source-image points of target position ``i`` where its frame is shown."""
        if self.place != "target":
            return pos
        m = np.asarray(self.remap.placement[i], dtype=np.float64)
        return pos @ m[:2, :2].T + m[:2, 2]

    @property
    def several(self) -> bool:
        return len(self.takes) > 1

    def deg(self, i: int) -> str:
        """Target position ``i``'s limb-angle error, ``" 6.1°"``, or nothing if not known."""
        return "" if self.degrees is None else f"{float(self.degrees[i]):.1f}°"

    def name(self, i: int) -> str:
        """The source frame target position ``i`` shows: ``57``, or ``take32:57`` in a library."""
        s = int(self.remap.source_frames[i])
        return f"{self.remap.take_of(i)}:{s}" if self.several else str(s)

    def lib_segments(self) -> np.ndarray:
        """The remap's segments on the library's frame numbers."""
        r = self.remap
        return r.segments + self.lib.offsets[r.segment_takes][:, None]

    def take_bands(self) -> list[tuple[str, int, int]]:
        """(name, first, last) of every take on the library's frame numbers (none for one)."""
        if not self.several:
            return []
        f = self.source.frames
        st = self.lib.starts
        return [(t.ref.name, int(f[st[k]]), int(f[st[k + 1] - 1])) for k, t in enumerate(self.takes)]

    def frame_image(self, i: int) -> np.ndarray:
        """The footage frame target position ``i`` shows, 8-bit: where it was filmed, or with
        :meth:`placed` ``target`` moved onto the target's image (the report's background
        around it)."""
        take = int(self.remap.source_takes[i])
        if self.sources[take] is None:
            w, h = self.source.image_size
            img = np.full((h, w, 3), 0, np.uint8)
        else:
            pixels, _, space = self.sources[take].pixels(int(self.remap.source_frames[i]))
            img = to_8bit(pixels, space)
        if self.place != "target":
            return img
        w, h = self.remap.target_image_size
        m = np.asarray(self.remap.placement[i], dtype=np.float64)[:2]
        return cv2.warpAffine(img, m, (int(w), int(h)), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=BG)

    def tile(self, i: int, note: str = "", height: int = TILE_HEIGHT) -> np.ndarray:
        """Target frame at position ``i``: the target skeleton alone, then the chosen source
        frame cropped to the figure with its skeleton and the target's laid over it."""
        r = self.remap
        t = int(r.target_frames[i])
        spos = self._moved(i, self.source.positions[self.picks[i]])
        tpos = self.target.positions[self.tindex[t]]
        size = (int(round(height * TILE_ASPECT)), height)
        placed = self.place == "target"
        # placed: cropped around the target's figure, the target skeleton where it is (how
        # well the sprite lands); as filmed: around the source's, the target's aligned to it
        window = (_window(_box(tpos), self.target.image_size) if placed
                  else _window(_box(spos), self.source.image_size))
        right, k, off = _crop(self.frame_image(i), window, size)
        limbs = self.source.topology.limbs
        _draw_skeleton(right, spos, limbs, k, off, SOURCE_COLOUR, 2)
        flagged = self.review.flagged_mask[self.picks[i]] & np.isfinite(spos).all(axis=1)
        for j in np.flatnonzero(flagged):
            cv2.circle(right, tuple(np.rint(spos[j] * k + off).astype(int)), 6, (60, 60, 235), 1,
                       cv2.LINE_AA)
        if self.target_over is not None:
            over = self.target_over.positions[self.tindex[t]]
            _draw_skeleton(right, over if placed else _aligned(over, spos), limbs, k, off,
                           TARGET_COLOUR, 2)
        left = np.full((height, size[0], 3), BG, np.uint8)
        _, tk, toff = _crop(left, _window(_box(tpos), self.target.image_size), size)
        _draw_skeleton(left, tpos, self.target.topology.limbs, tk, toff, TARGET_COLOUR, 2)
        out = np.concatenate([left, right], axis=1)
        cv2.line(out, (size[0], 0), (size[0], height), (90, 90, 90), 1)
        text(out, f"target {t}", (4, 14), 0.42)
        text(out, f"source {self.name(i)}", (size[0] + 4, 14), 0.42, backing=True)
        text(out, f"cost {float(r.cost[i]):.2f}" + (f" = {self.deg(i)} off" if self.deg(i) else "")
             + (f"  {note}" if note else ""), (4, height - 6), 0.42)
        return out


def _exr_strip(pattern: str, frames) -> list[tuple[int, np.ndarray | None]]:
    """Rendered frames through the OCIO config's default display and view (composited over
    mid grey), each ``EXR_HEIGHT`` high; ``None`` for a frame that is not on disk."""
    import OpenImageIO as oiio

    from usdsprite.formats import colour
    from usdsprite.formats.media import frame_path
    out = []
    for f in frames:
        path = frame_path(pattern, int(f))
        if not path.exists():
            out.append((int(f), None))
            continue
        buf = oiio.ImageBuf(str(path))
        if buf.has_error:
            raise InputError(f"cannot read rendered frame {f}: {buf.geterror()}", path=path)
        out.append((int(f), thumbnail(buf, colour.of_image(buf.spec(), str(path)), EXR_HEIGHT)))
    return out


def _frames_on_disk(pattern: str):
    import re

    from usdsprite.formats.media import pattern_glob
    folder, glob = Path(pattern).parent, pattern_glob(pattern)
    head, _, tail = glob.partition("*")
    number = re.compile(re.escape(head) + r"(-?\d+)" + re.escape(tail) + "$")
    for p in folder.glob(glob):
        m = number.match(p.name)
        if m:
            yield int(m.group(1))


def thumbnail(buf, space: str, height: int = TILE_HEIGHT) -> np.ndarray:
    """``buf`` (premultiplied RGBA or RGB, colour space ``space``) as BGR uint8 for the page:
    its display window over mid grey, through the OCIO config's default display and view."""
    import OpenImageIO as oiio

    from usdsprite.formats import colour
    if buf.roi != buf.roi_full:  # a placed frame: its data window shown inside its display window
        buf = oiio.ImageBufAlgo.crop(buf, buf.roi_full)
        buf.set_origin(buf.roi_full.xbegin, buf.roi_full.ybegin)
    spec = buf.spec()
    px = buf.get_pixels(oiio.FLOAT).reshape(spec.height, spec.width, spec.nchannels)
    rgb = np.repeat(px[..., :1], 3, axis=2) if spec.nchannels < 3 else px[..., :3].copy()
    if spec.alpha_channel >= 0:
        rgb += (1 - px[..., spec.alpha_channel:spec.alpha_channel + 1]) * 0.18
    # made small first, in linear light, then shown: the view transform costs per pixel
    width = max(1, int(round(spec.width * height / spec.height)))
    rgb = cv2.resize(np.nan_to_num(rgb).astype(np.float32), (width, height), interpolation=cv2.INTER_AREA)
    small = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    small.set_pixels(oiio.ROI(), np.ascontiguousarray(rgb))
    shown = oiio.ImageBufAlgo.ociodisplay(small, "", "", fromspace=colour.resolve(space))
    if shown.has_error:
        raise InputError(f"OCIO cannot show {space!r}: {shown.geterror()}")
    rgb8 = (np.clip(shown.get_pixels(oiio.FLOAT)[..., :3], 0, 1) * 255 + 0.5).astype(np.uint8)
    return cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR)


def _rel(path, page: Path) -> str:
    return os.path.relpath(Path(path).resolve(), page.resolve().parent)


def _e(value) -> str:
    return html.escape(str(value))


STYLE = """body{font:14px system-ui,sans-serif;background:#1e1e1e;color:#ddd;margin:20px;max-width:1400px}
img.plot{max-width:100%;display:block;margin:8px 0} table{border-collapse:collapse;margin:6px 0}
td,th{border:1px solid #444;padding:2px 8px;text-align:left} .n{font-size:22px;font-weight:bold}
#warnings{border:2px solid #c84;background:#3a2a1a;padding:6px 14px;margin:10px 0}
#advice{border:1px solid #6a6;background:#1f2a1f;padding:6px 14px;margin:10px 0}
#warnings li{margin:4px 0} .ok{border:1px solid #4a4;background:#1a2a1a;padding:6px 14px}
.tiles{display:flex;flex-wrap:wrap;gap:10px} figure{margin:0} figcaption{font-size:12px;color:#bbb}
.pair{display:flex;gap:2px} tr.differs td{background:#3a3a10} video{width:900px;max-width:100%}
.legend span{margin-right:14px} a{color:#8cf}"""


def _warnings_html(warnings: list[str], who: str = "") -> str:
    if not warnings:
        return f'<p class="ok" id="warnings-ok">{_e(who)}nothing suspect found</p>'
    items = "".join(f"<li>{_e(w)}</li>" for w in warnings)
    return f'<div id="warnings"><strong>{_e(who)}check before approving:</strong><ul>{items}</ul></div>'


def _marks(rep: _Remap):
    rv = rep.review
    stretches = [(x.first, x.last, f"W{k + 1}") for k, x in enumerate(rv.stretches)]
    tf = rep.remap.target_frames
    jumps = [(int(tf[j]), f"J{k + 1}") for k, j in enumerate(rv.jumps)]
    return stretches, jumps


def _figure(img: np.ndarray, caption: str, cls: str = "tile") -> str:
    return (f'<figure class="{cls}"><img src="{_jpeg_uri(img)}" alt="{_e(caption)}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _stretch_section(rep: _Remap) -> tuple[str, list[np.ndarray]]:
    rv, cost = rep.review, rep.remap.cost
    if not rv.stretches:
        return (f"<p>No frame costs more than the peak threshold {rv.threshold:.2f} "
                f"(median {rv.median_cost:.2f}).</p>"), []
    rows = "".join(f"<tr><td>W{k + 1}</td><td>{format_ranges([(x.first, x.last)])}</td><td>{x.length}</td>"
                   f"<td>{x.peak_cost:.2f} at {int(rep.remap.target_frames[x.peak])}</td>"
                   f"<td>{rep.deg(x.peak)}</td><td>{x.mean_cost:.2f}</td></tr>" for k, x in enumerate(rv.stretches))
    tiles, figs = [], []
    for k, x in enumerate(rv.stretches[:MOST_STRETCHES]):
        img = rep.tile(x.peak, f"W{k + 1} peak")
        tiles.append(img)
        figs.append(_figure(img, f"W{k + 1}: target {x.first}-{x.last}, peak {float(cost[x.peak]):.2f} "
                                 f"at {int(rep.remap.target_frames[x.peak])}"))
    more = (f"<p>{len(rv.stretches) - MOST_STRETCHES} more stretches in the table.</p>"
            if len(rv.stretches) > MOST_STRETCHES else "")
    return (f"<p>Frames costing more than {rv.threshold:.2f} (3&times; the median {rv.median_cost:.2f}, "
            f"at least the cost of every limb 20&deg; off), worst first.</p>"
            f'<table id="stretches"><tr><th></th><th>target frames</th><th>frames</th><th>peak</th>'
            f'<th>limb-angle error at the peak</th><th>mean cost</th></tr>{rows}</table><div class="tiles" id="peak-tiles">{"".join(figs)}'
            f"</div>{more}"), tiles


def _jump_section(rep: _Remap) -> tuple[str, list[np.ndarray]]:
    rv, r = rep.review, rep.remap
    if not len(rv.jumps):
        return "<p>No jumps: every move holds or plays on within a clip.</p>", []
    rows = "".join(f"<tr><td>J{k + 1}</td><td>{int(r.target_frames[j])} &rarr; {int(r.target_frames[j + 1])}"
                   f"</td><td>{_e(rep.name(j))} &rarr; {_e(rep.name(j + 1))}</td>"
                   f"<td>{float(r.cost[j + 1]):.2f}</td><td>{rep.deg(j + 1)}</td></tr>"
                   for k, j in enumerate(rv.jumps.tolist()))
    figs, tiles = [], []
    for k, j in enumerate(rv.jumps[:MOST_JUMPS].tolist()):
        before, after = rep.tile(j, "before"), rep.tile(j + 1, "after")
        pair = np.concatenate([before, np.full((before.shape[0], 6, 3), 90, np.uint8), after], axis=1)
        tiles.append(pair)
        figs.append(_figure(pair, f"J{k + 1}: target {int(r.target_frames[j])} -> "
                                  f"{int(r.target_frames[j + 1])}, source {rep.name(j)} -> "
                                  f"{rep.name(j + 1)}", "tile jump"))
    more = (f"<p>Tiles for the first {MOST_JUMPS}; the other {len(rv.jumps) - MOST_JUMPS} are in the "
            "table.</p>" if len(rv.jumps) > MOST_JUMPS else "")
    return (f'<table id="jump-table"><tr><th></th><th>target frames</th><th>source frames</th>'
            f'<th>cost after</th><th>limb-angle error after</th></tr>{rows}</table>'
            f'<div class="tiles" id="jump-tiles">{"".join(figs)}</div>{more}'), tiles


def _movements_html(rep: _Remap, most: int = 24) -> str:
    bands = sorted({(int(a), int(b)) for a, b in rep.remap.segments})
    items = ", ".join(f"M{k + 1}: source {a}-{b}" for k, (a, b) in enumerate(bands[:most]))
    more = f", and {len(bands) - most} more" if len(bands) > most else ""
    return f'<p id="movements">{len(bands)} movements used: {_e(items) or "none"}{more}.</p>'


def _overview(rep: _Remap) -> tuple[str, list[np.ndarray]]:
    n = len(rep.remap.target_frames)
    picks = np.unique(np.linspace(0, n - 1, OVERVIEW).round().astype(int))
    tiles = [rep.tile(int(i)) for i in picks]
    figs = [_figure(img, f"target {int(rep.remap.target_frames[i])}") for img, i in zip(tiles, picks)]
    return f'<div class="tiles" id="overview">{"".join(figs)}</div>', tiles


def _exr_section(rep: _Remap, exr: str | None, page: Path) -> tuple[str, list[np.ndarray], list[str]]:
    """The strip of rendered frames, its images, and warnings (frames that are not what the
    remap picks: an older render, or another remap's)."""
    if not exr:
        return ("<p>Not given: <code>usdsprite report REMAP -o PAGE --exr 'sprite.####.exr'</code> "
                "shows the rendered frames here.</p>"), [], []
    from usdsprite.formats.media import frame_path
    from usdsprite.render.exr import header_value
    tf = rep.remap.target_frames
    on_disk = sorted(_frames_on_disk(exr))
    if not on_disk:
        raise InputError("no rendered frame found: render first, or give the pattern render wrote",
                         path=exr)
    # render numbers its frames from --start: the headers of a few say where the sequence
    # starts (most of them: one stray frame does not shift the strip)
    starts = []
    for f in on_disk[:5]:
        shown = header_value(frame_path(exr, f), "usdsprite:targetFrame")
        position = np.flatnonzero(tf == shown) if shown is not None else []
        if len(position):
            starts.append(f - int(position[0]))
    if not starts:
        raise InputError(f"frame {on_disk[0]} shows no target frame of this remap: is it the render "
                         "of another remap?", path=frame_path(exr, on_disk[0]))
    start = max(set(starts), key=starts.count)
    wanted = np.unique(np.linspace(0, len(tf) - 1, EXR_THUMBNAILS).round().astype(int))
    strip = _exr_strip(exr, [start + int(i) for i in wanted])
    present = [(f, img) for f, img in strip if img is not None]
    missing = [f for f, img in strip if img is None]
    stale = []
    for i, (f, img) in zip(wanted.tolist(), strip):
        shows = header_value(frame_path(exr, f), "usdsprite:sourceFrame") if img is not None else None
        take = header_value(frame_path(exr, f), "usdsprite:sourceTake") if img is not None else None
        if rep.several and take is not None:
            shows = None if shows is None else f"{take}:{int(shows)}"
        elif shows is not None:
            shows = str(int(shows))
        if shows is not None and shows != rep.name(i):
            stale.append(f"{f} shows source frame {shows}, the remap picks {rep.name(i)}")
    warnings = ([f"the rendered frames are not this remap's (an older render, or another "
                 f"remap's): frame {stale[0]}; {len(stale)} of {len(present)} thumbnails differ"]
                if stale else [])
    figs = "".join(_figure(img, f"frame {f}", "exr") for f, img in present)
    note = (f"<p>Not on disk: frames {', '.join(map(str, missing))}.</p>" if missing else "")
    return (f"<p>{_e(_rel(exr, page))}, through the OCIO config's default display and view, "
            f'over mid grey.</p><div class="tiles" id="exr-strip">{figs}</div>{note}'), \
        [_labelled(img, f"frame {f}") for f, img in present], warnings


def _labelled(img: np.ndarray, label: str) -> np.ndarray:
    out = img.copy()
    text(out, label, (5, 17), 0.5, FG, backing=True)
    return out


def _movie_section(movie: Path | None, page: Path) -> str:
    if movie is None:
        return "<p>Not made: <code>--movie preview.webm</code> adds it.</p>"
    rel = _e(_rel(movie, page))
    if movie.suffix.lower() == ".webm":
        return (f'<video id="movie" controls loop src="{rel}"></video>'
                f'<p><a id="movie-link" href="{rel}">{rel}</a></p>')
    return (f'<p><a id="movie-link" href="{rel}">{rel}</a> (MPEG-4 part 2: plays in VLC, ffplay, '
            "RV, not in browsers; <code>--movie preview.webm</code> plays in this page)</p>")


def _counts(rep: _Remap) -> dict:
    st, rv, cost = rep.review.counts, rep.review, rep.remap.cost
    return {"jumps": st["jumps"], "longest freeze": st["longest_freeze"], "stutters": st["stutters"],
            "source frames used": f"{rv.used} of {rep.source.n_frames}",
            "frames above threshold": sum(x.length for x in rv.stretches),
            "bridged frames": sum(b - a + 1 for a, b in rv.fallback),
            "median cost": f"{rv.median_cost:.3f}", "mean cost": f"{float(np.mean(cost)):.3f}",
            **({} if rep.degrees is None else {
                "median limb-angle error": f"{float(np.median(rep.degrees)):.1f}°",
                "mean limb-angle error": f"{float(np.mean(rep.degrees)):.1f}°"}),
            "flagged joints in frames used": f"{100 * rv.flag_rate:.1f} %"}


def _page(title: str, body: str) -> str:
    return (f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title>'
            f"<style>{STYLE}</style></head>\n<body>\n{body}\n</body></html>\n")


def build_report(remap_path, out_html, png=None, movie=None, exr=None, place: str | None = None) -> dict:
    """Write the HTML report (and optionally a PNG of it and a preview movie). ``place``:
    ``target`` shows the tiles and the movie with each frame placed where the target is
    (``render --place target``), ``source`` where it was filmed; by default as the ``exr``
    frames were rendered (their ``usdsprite:place``), else ``source``."""
    out_html = Path(out_html)
    _check_exr(exr)
    _check_outputs(out_html, png, movie)
    rep = _Remap(remap_path)
    rep.placed(place or _exr_place(exr) or "source")
    r, rv = rep.remap, rep.review
    stretches, jumps = _marks(rep)
    ends = (int(rep.source.frames[0]), int(rep.source.frames[-1]))
    plot = plot_remap(r.target_frames, rep.lib_frames, ends, rep.lib_segments(), stretches, jumps,
                      rv.flagged_mask.sum(axis=1), rep.source.frames, takes=rep.take_bands())
    cost = plot_cost(r.target_frames, r.cost, rv.threshold, stretches, jumps)
    degrees = (None if rep.degrees is None else
               plot_cost(r.target_frames, rep.degrees, None, stretches, jumps,
                         ylabel="limb-angle error (deg)"))
    stretch_html, stretch_tiles = _stretch_section(rep)
    jump_html, jump_tiles = _jump_section(rep)
    overview_html, overview_tiles = _overview(rep)
    exr_html, exr_tiles, exr_warnings = _exr_section(rep, exr, out_html)
    written = {"html": out_html}
    if movie:
        written["movie"] = _movie(rep, Path(movie))
    counts = "".join(f'<tr><td>{_e(k)}</td><td class="n-{k.split()[0]}">{_e(v)}</td></tr>'
                     for k, v in _counts(rep).items())
    settings = "".join(f"<tr><td>{_e(k)}</td><td>{_e(json.dumps(v))}</td></tr>"
                       for k, v in sorted(r.settings.items()))
    body = f"""<h1>{_e(r.path.name)}</h1>
<p id="about">source <a href="{_e(_rel(r.source, out_html))}">{_e(_rel(r.source, out_html))}</a> &rarr;
target <a href="{_e(_rel(r.target, out_html))}">{_e(_rel(r.target, out_html))}</a>;
{len(r.target_frames)} target frames ({int(r.target_frames[0])}-{int(r.target_frames[-1])}) at {r.fps:g} fps;
usdsprite {_e(usdsprite.__version__)}</p>
{_warnings_html(rv.warnings + exr_warnings)}
{_advice_html(rep.advice)}
<div id="counts"><span class="n" id="jumps">{rep.review.counts['jumps']}</span> jumps &nbsp;
<span class="n" id="freeze">{rep.review.counts['longest_freeze']}</span> longest freeze &nbsp;
<span class="n" id="stutters">{rep.review.counts['stutters']}</span> stutters &nbsp;
<span class="n" id="used">{rv.used}</span> of {rep.source.n_frames} source frames used</div>
<table id="count-table">{counts}</table>
<h2>Chosen source frame per target frame</h2>
<p class="legend"><span>yellow: the chosen source frame</span><span>bands M1, M2&hellip;: the source's
movements used</span><span>red spans W1&hellip;: worst stretches</span><span>triangles J1&hellip;:
jumps</span><span>red strip on the source axis: frames with joints the tracker flagged</span></p>
<img class="plot" id="plot" alt="source frame per target frame" src="{_uri(plot)}">
{_movements_html(rep)}
<h2>Pose cost per target frame</h2>
<p>The matcher's own scale. Below it, what a viewer sees: how far the chosen frame's limbs point
from the target's on screen, the mean over the limbs, in degrees.</p>
<img class="plot" id="cost" alt="cost per frame" src="{_uri(cost)}">
{"" if degrees is None else f'<img class="plot" id="degrees" alt="limb-angle error per frame" src="{_uri(degrees)}">'}
<h2>Worst stretches</h2>{stretch_html}
<h2>Jumps</h2><p>Each: the frame before the jump, then the frame after. In every tile the target
skeleton (magenta) alone, then the chosen source frame with its tracked skeleton (green; joints the
tracker flagged circled red) and the target's laid over it, aligned by centre and size.</p>{jump_html}
<h2>Over the shot</h2><p id="place">{_e(_PLACE_NOTE[rep.place])}</p>{overview_html}
<h2>Rendered frames</h2>{exr_html}
<h2>Preview movie</h2>{_movie_section(written.get("movie"), out_html)}
<h2>Settings</h2><table id="settings">{settings}</table>"""
    with atomic_output(out_html) as tmp:
        tmp.write_text(_page(f"usdsprite report: {r.path.name}", body), encoding="utf-8")
    if png:
        sheet = Sheet(plot.shape[1])
        sheet.title(f"usdsprite report: {r.path.name}")
        sheet.lines([f"source {_rel(r.source, Path(png))}  ->  target {_rel(r.target, Path(png))}",
                     f"{len(r.target_frames)} target frames ({int(r.target_frames[0])}-"
                     f"{int(r.target_frames[-1])}) at {r.fps:g} fps; " + "; ".join(
                         f"{k} {v}" for k, v in _counts(rep).items())])
        sheet.lines(rv.warnings + exr_warnings or ["nothing suspect found"],
                    WARN if rv.warnings or exr_warnings else FG, bullet="- ")
        sheet.lines(rep.advice, ADVICE, bullet="- ")
        sheet.section("Chosen source frame per target frame (yellow); bands M: movements; "
                      "W: worst stretches; J: jumps")
        sheet.image(plot)
        sheet.section("Pose cost per target frame" + ("" if degrees is None else
                                                      ", and the limb-angle error in degrees"))
        sheet.image(cost)
        if degrees is not None:
            sheet.image(degrees)
        for label, tiles, per_row, most in (
                ("Worst stretches: the frame at each peak", stretch_tiles, 3, PNG_TILES),
                ("Jumps: the frame before, then after", jump_tiles, 1, PNG_TILES // 2),
                ("Over the shot", overview_tiles, 4, OVERVIEW),
                ("Rendered frames", exr_tiles, 4, EXR_THUMBNAILS)):
            if tiles:
                more = f" (the first {most} of {len(tiles)}; every one is on the HTML page)" \
                    if len(tiles) > most else ""
                sheet.section(label + more)
                sheet.rows(tiles[:most], per_row)
        _write_png(Path(png), sheet.render())
        written["png"] = Path(png)
    return written


_PLACE_NOTE = {
    "source": "Tiles and movie show each chosen frame where it was filmed (render --place source); "
              "the target skeleton is laid over it aligned by centre and size.",
    "target": "Tiles and movie show each chosen frame placed where the target is (render --place "
              "target), the target skeleton where it is: how well the sprite lands on it."}


def _advice_html(advice: list[str]) -> str:
    if not advice:
        return ""
    items = "".join(f"<li>{_e(a)}</li>" for a in advice)
    return f'<div id="advice"><strong>why, and what would help:</strong><ul>{items}</ul></div>'


def _exr_place(exr) -> str | None:
    """How the ``exr`` sequence was rendered (its first frame's ``usdsprite:place``)."""
    if not exr:
        return None
    from usdsprite.formats.media import frame_path
    from usdsprite.render.exr import header_value
    on_disk = sorted(_frames_on_disk(exr))
    return header_value(frame_path(exr, on_disk[0]), "usdsprite:place") if on_disk else None


def _check_exr(exr) -> None:
    from usdsprite.errors import UsageError
    from usdsprite.formats.media import is_sequence_pattern
    if exr and not is_sequence_pattern(str(exr)):
        raise UsageError("--exr takes the rendered sequence's frame pattern, such as "
                         "'exr/sprite.####.exr'", path=exr)


def _check_outputs(*paths) -> None:
    """Every output's folder made and writable before any work."""
    for path in paths:
        if path:
            output_folder(Path(path).parent, Path(path))
    if len(paths) > 2 and paths[2] and Path(paths[2]).suffix.lower() not in (".webm", ".mp4"):
        from usdsprite.errors import UsageError
        raise UsageError("the preview movie must end in .webm (plays in the page) or .mp4",
                         path=paths[2])


def _write_png(path: Path, img: np.ndarray) -> None:
    with atomic_output(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OutputError("cannot write the PNG", path=path)


def build_comparison(a_path, b_path, out_html, png=None) -> dict:
    """Write a page comparing two remaps of the same target."""
    out_html = Path(out_html)
    _check_outputs(out_html, png)
    a, b = _Remap(a_path), _Remap(b_path)
    ra, rb = a.remap, b.remap
    if ra.target.resolve() != rb.target.resolve() or not np.array_equal(ra.target_frames, rb.target_frames):
        raise InputError(f"the two remaps are of different targets ({ra.target} and {rb.target}): "
                         "compare remaps of one target", path=b_path)
    # two sources are a fair comparison too: the plot spans both ranges
    lo = min(int(a.source.frames[0]), int(b.source.frames[0]))
    hi = max(int(a.source.frames[-1]), int(b.source.frames[-1]))
    sa, ja = _marks(a)
    plot = plot_remap(ra.target_frames, a.lib_frames, (lo, hi), a.lib_segments(), sa, ja,
                      picks_b=b.lib_frames, takes=a.take_bands())
    cost = plot_cost(ra.target_frames, ra.cost, a.review.threshold, sa, ja, cost_b=rb.cost)
    ca, cb = _counts(a), _counts(b)
    counts = "".join(f"<tr><td>{_e(k)}</td><td>{_e(ca[k])}</td><td>{_e(cb[k])}</td></tr>" for k in ca)
    keys = sorted(set(ra.settings) | set(rb.settings))
    rows = []
    for k in keys:
        va, vb = ra.settings.get(k), rb.settings.get(k)
        cls = ' class="differs"' if va != vb else ""
        rows.append(f"<tr{cls}><td>{_e(k)}</td><td>{_e(json.dumps(va))}</td><td>{_e(json.dumps(vb))}</td></tr>")
    # where the two differ most: the frames with the largest cost difference where the picks differ
    picks_a = [a.name(i) for i in range(len(ra.source_frames))]
    picks_b = [b.name(i) for i in range(len(rb.source_frames))]
    differs = np.array([x != y for x, y in zip(picks_a, picks_b)])
    diff = np.abs(ra.cost.astype(np.float64) - rb.cost) * differs
    order = [int(i) for i in np.argsort(-diff, kind="stable")[:4] if diff[i] > 0]
    figs, tiles = [], []
    for i in order:
        pair = np.concatenate([a.tile(i, "A"), np.full((TILE_HEIGHT, 6, 3), 90, np.uint8), b.tile(i, "B")], axis=1)
        tiles.append(pair)
        figs.append(_figure(pair, f"target {int(ra.target_frames[i])}: A shows source "
                                  f"{picks_a[i]} (cost {float(ra.cost[i]):.2f}), B source "
                                  f"{picks_b[i]} (cost {float(rb.cost[i]):.2f})", "tile pair"))
    differ = int(differs.sum())
    name_a, name_b = _rel(ra.path, out_html), _rel(rb.path, out_html)
    body = f"""<h1>{_e(ra.path.name)} vs {_e(rb.path.name)}</h1>
<p id="about">A: <a href="{_e(name_a)}">{_e(name_a)}</a>, B: <a href="{_e(name_b)}">{_e(name_b)}</a>;
target {_e(_rel(ra.target, out_html))}, {len(ra.target_frames)} frames; the two pick different source
frames for <span id="differ">{differ}</span> of them; usdsprite {_e(usdsprite.__version__)}</p>
{_warnings_html(a.review.warnings, "A: ")}{_warnings_html(b.review.warnings, "B: ")}
<table id="count-table"><tr><th></th><th>A</th><th>B</th></tr>{counts}</table>
<h2>Chosen source frame per target frame</h2>
<p class="legend"><span>yellow, thick: A</span><span>blue, thin: B</span><span>bands, W and J marks: A's</span></p>
<img class="plot" id="plot" alt="source frame per target frame, A and B" src="{_uri(plot)}">
<h2>Pose cost per target frame</h2>
<img class="plot" id="cost" alt="cost per frame, A and B" src="{_uri(cost)}">
<h2>Where they differ most</h2><div class="tiles" id="differ-tiles">{"".join(figs) or "<p>Nowhere.</p>"}</div>
<h2>Settings</h2><table id="settings"><tr><th></th><th>A</th><th>B</th></tr>{"".join(rows)}</table>"""
    with atomic_output(out_html) as tmp:
        tmp.write_text(_page(f"usdsprite: {ra.path.name} vs {rb.path.name}", body), encoding="utf-8")
    written = {"html": out_html}
    if png:
        sheet = Sheet(plot.shape[1])
        sheet.title(f"usdsprite: {ra.path.name} (A) vs {rb.path.name} (B)")
        sheet.lines([f"target {_rel(ra.target, Path(png))}, {len(ra.target_frames)} frames; the two "
                     f"pick different source frames for {differ} of them"] +
                    [f"{k}: A {ca[k]}, B {cb[k]}" for k in ca])
        sheet.lines([f"A: {w}" for w in a.review.warnings] + [f"B: {w}" for w in b.review.warnings],
                    WARN, bullet="- ")
        sheet.section("Chosen source frame per target frame: A yellow, B blue")
        sheet.image(plot)
        sheet.section("Pose cost per target frame: A yellow, B blue")
        sheet.image(cost)
        if tiles:
            sheet.section("Where they differ most: A, then B")
            sheet.rows(tiles, 1)
        _write_png(Path(png), sheet.render())
        written["png"] = Path(png)
    return written


def _movie(rep: _Remap, path: Path, height: int = 360) -> Path:
    """The target skeleton beside the assembled frames, at the target's rate: ``.webm`` (VP8,
    plays in browsers and in the page) or ``.mp4`` (MPEG-4 part 2)."""
    suffix = path.suffix.lower()
    r = rep.remap
    first = _movie_frame(rep, 0, height)
    size = (first.shape[1] // 2 * 2, first.shape[0] // 2 * 2)
    with atomic_output(path) as tmp:
        fourcc = cv2.VideoWriter_fourcc(*("VP80" if suffix == ".webm" else "mp4v"))
        with captured_output():  # FFmpeg's note that WebM has no codec tags
            vw = cv2.VideoWriter(str(tmp), cv2.CAP_FFMPEG, fourcc, r.fps, size)
        if not vw.isOpened():
            raise OutputError("cannot write the movie", path=path)
        for i in range(len(r.target_frames)):
            vw.write(cv2.resize(_movie_frame(rep, i, height), size))
        vw.release()
    return path


def _movie_frame(rep: _Remap, i: int, height: int) -> np.ndarray:
    """Target skeleton (left) beside the whole chosen source frame with its skeleton."""
    r = rep.remap
    t = int(r.target_frames[i])
    src = rep.frame_image(i)
    k = height / src.shape[0]
    right = cv2.resize(src, (max(1, int(src.shape[1] * k)), height), interpolation=cv2.INTER_AREA)
    _draw_skeleton(right, rep._moved(i, rep.source.positions[rep.picks[i]]), rep.source.topology.limbs, k)
    if rep.place == "target" and rep.target_over is not None:
        _draw_skeleton(right, rep.target_over.positions[rep.tindex[t]], rep.source.topology.limbs, k,
                       colour=TARGET_COLOUR, width=1)
    tw, th = rep.target.image_size
    tk = height / th
    left = np.full((height, max(1, int(tw * tk)), 3), BG, np.uint8)
    _draw_skeleton(left, rep.target.positions[rep.tindex[t]], rep.target.topology.limbs, tk,
                   colour=TARGET_COLOUR)
    out = np.concatenate([left, right], axis=1)
    text(out, f"target {t} / source {rep.name(i)}", (5, 15), 0.45, FG, backing=True)
    return out
