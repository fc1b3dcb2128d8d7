"""The report's plots, drawn with OpenCV: axes with ticks and units, marks shared by both.

Both plots have the same x mapping (target frames, same margins), so a stretch or a jump
marked on one lies under the same mark on the other.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

BG = (30, 30, 30)
FG = (220, 220, 220)
GRID = (60, 60, 60)
LINE = (80, 200, 255)      # BGR: orange-ish yellow
LINE_B = (255, 160, 90)    # the second remap of a comparison
STRETCH = (40, 40, 150)    # dark red span
JUMP = (60, 220, 255)
FLAG = (60, 60, 235)
TAKE = (200, 200, 200)     # where a take of a library starts
FONT = cv2.FONT_HERSHEY_SIMPLEX
MARGINS = (78, 70, 26, 44)  # left, right, top, bottom


def nice_ticks(lo: float, hi: float, most: int = 9, integer: bool = False) -> np.ndarray:
    """Round values (1, 2, 5 times a power of ten) covering ``lo``..``hi``, at most ``most``."""
    span = max(float(hi) - float(lo), 1e-9)
    raw = span / max(most - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10, 20) if m * mag >= raw)
    if integer:
        step = max(1, round(step))
    first = math.ceil(lo / step) * step
    return np.arange(first, hi + step * 1e-6, step)


def _label(v: float) -> str:
    return f"{v:.0f}" if float(v).is_integer() else f"{v:.3g}"


def text(img, s: str, org, scale=0.45, colour=FG, anchor="left", backing: bool = False):
    """``s`` at ``org`` (its baseline); ``backing``: on a dark box, readable over footage."""
    (w, h), base = cv2.getTextSize(s, FONT, scale, 1)
    x, y = org
    if anchor == "right":
        x -= w
    elif anchor == "centre":
        x -= w // 2
    if backing:
        cv2.rectangle(img, (int(x) - 2, int(y) - h - 2), (int(x) + w + 2, int(y) + base), BG, -1)
    cv2.putText(img, s, (int(x), int(y)), FONT, scale, colour, 1, cv2.LINE_AA)


class Axes:
    """A plot area: data ranges mapped to pixels, with ticked, labelled axes."""

    def __init__(self, size, xr, yr, xlabel: str, ylabel: str, integer_y: bool = True):
        self.w, self.h = size
        self.img = np.full((self.h, self.w, 3), BG, np.uint8)
        self.ml, self.mr, self.mt, self.mb = MARGINS
        self.x0, self.x1 = float(xr[0]), float(max(xr[1], xr[0] + 1))
        self.y0, self.y1 = float(yr[0]), float(max(yr[1], yr[0] + 1e-6))
        self.xlabel, self.ylabel, self.integer_y = xlabel, ylabel, integer_y
        self._free = {}  # per label row: the first x a new label may start at (no overlaps)

    def _label_at(self, row: str, x: int, y: int, label: str, colour, scale=0.35) -> None:
        """``label`` at ``x`` unless it would run into the last one in its row."""
        if not label or x < self._free.get(row, -1):
            return
        (w, _), _ = cv2.getTextSize(label, FONT, scale, 1)
        text(self.img, label, (x, y), scale, colour)
        self._free[row] = x + w + 3

    def X(self, x):
        return self.ml + (np.asarray(x, dtype=np.float64) - self.x0) / (self.x1 - self.x0) * (
            self.w - self.ml - self.mr)

    def Y(self, y):
        return self.h - self.mb - (np.asarray(y, dtype=np.float64) - self.y0) / (self.y1 - self.y0) * (
            self.h - self.mt - self.mb)

    def span(self, a: float, b: float, colour, label: str = "") -> None:
        """A vertical band over x in ``[a, b]`` (inclusive frames: drawn to ``b + 1``)."""
        xa, xb = int(self.X(a)), max(int(self.X(b + 1)), int(self.X(a)) + 2)
        cv2.rectangle(self.img, (xa, self.mt), (xb, self.h - self.mb), colour, -1)
        self._label_at("span", xa + 1, self.mt + 11, label, FG)

    def hband(self, a: float, b: float, colour, label: str = "") -> None:
        """A horizontal band over y in ``[a, b]``, labelled in the right margin."""
        ya, yb = int(self.Y(b)), int(self.Y(a))
        cv2.rectangle(self.img, (self.ml, ya), (self.w - self.mr, yb), colour, -1)
        if label and yb - ya >= 9:
            text(self.img, label, (self.w - self.mr + 4, (ya + yb) // 2 + 4), 0.35, FG)

    def hline(self, y: float, colour, label: str = "") -> None:
        yy = int(self.Y(y))
        for x in range(self.ml, self.w - self.mr, 10):
            cv2.line(self.img, (x, yy), (min(x + 5, self.w - self.mr), yy), colour, 1)
        if label:
            text(self.img, label, (self.w - self.mr - 4, yy - 4), 0.38, colour, "right")

    def line(self, xs, ys, colour, thickness=2) -> None:
        ys = np.clip(np.asarray(ys, dtype=np.float64), self.y0, self.y1)
        pts = np.stack([self.X(xs), self.Y(ys)], axis=1).round().astype(np.int32)
        cv2.polylines(self.img, [pts], False, colour, thickness, cv2.LINE_AA)

    def jump_marks(self, xs, labels) -> None:
        """A small triangle above the plot area and a thin line down at each jump."""
        for x, label in zip(xs, labels):
            xx = int(self.X(x + 0.5))
            cv2.line(self.img, (xx, self.mt), (xx, self.h - self.mb), (90, 130, 150), 1)
            tri = np.array([[xx - 5, self.mt - 10], [xx + 5, self.mt - 10], [xx, self.mt - 1]],
                           np.int32)
            cv2.fillPoly(self.img, [tri], JUMP)
            self._label_at("jump", xx + 6, self.mt - 2, label, JUMP, 0.33)

    def finish(self) -> np.ndarray:
        img, ml, mt = self.img, self.ml, self.mt
        right, bottom = self.w - self.mr, self.h - self.mb
        cv2.rectangle(img, (ml, mt), (right, bottom), FG, 1)
        for v in nice_ticks(self.x0, self.x1, 11, integer=True):
            x = int(self.X(v))
            cv2.line(img, (x, bottom), (x, bottom + 5), FG, 1)
            text(img, _label(v), (x, bottom + 18), 0.4, FG, "centre")
        for v in nice_ticks(self.y0, self.y1, 8, integer=self.integer_y):
            y = int(self.Y(v))
            cv2.line(img, (ml - 5, y), (ml, y), FG, 1)
            text(img, _label(v), (ml - 8, y + 4), 0.4, FG, "right")
        text(img, self.xlabel, ((ml + right) // 2, self.h - 6), 0.45, FG, "centre")
        # the y label, written sideways along the axis
        (tw, th), _ = cv2.getTextSize(self.ylabel, FONT, 0.45, 1)
        side = np.full((th + 8, tw + 4, 3), BG, np.uint8)
        cv2.putText(side, self.ylabel, (2, th + 2), FONT, 0.45, FG, 1, cv2.LINE_AA)
        side = cv2.rotate(side, cv2.ROTATE_90_COUNTERCLOCKWISE)
        y = max(0, (mt + bottom) // 2 - side.shape[0] // 2)
        img[y:y + side.shape[0], 2:2 + side.shape[1]] = side[:img.shape[0] - y]
        return img


def plot_remap(target_frames, picks, source_range, segments, stretches=(), jumps=(),
               flagged=None, source_frames=None, picks_b=None, takes=(), size=(1000, 420)) -> np.ndarray:
    """Chosen source frame (y, over the whole source) per target frame (x).

    ``segments``: source movements as bands, numbered in the right margin; ``stretches``:
    (first, last, label) target ranges shaded red; ``jumps``: (target frame, label) marks;
    ``flagged``: flagged joints per source frame (``source_frames``), drawn as a red strip
    on the source axis; ``picks_b``: a second remap's picks, for comparisons; ``takes``:
    (name, first, last) of each take of a library, a dashed line and the name at its start.
    """
    t = np.asarray(target_frames)
    ax = Axes(size, (t[0], t[-1] + 1), (source_range[0], source_range[1] + 1),
              "target frame", "source frame, take after take" if takes else "source frame")
    for k, (a, b) in enumerate(sorted({(int(a), int(b)) for a, b in segments})):
        ax.hband(a, b + 1, (55, 55, 70) if k % 2 else (45, 62, 50), f"M{k + 1}")
    for name, first, _ in takes:
        ax.hline(first, TAKE, f"take {name}")
    for first, last, label in stretches:
        ax.span(first, last, STRETCH, label)
    ax.jump_marks([j for j, _ in jumps], [lab for _, lab in jumps])
    step_x = np.repeat(t, 2)[1:]
    step_x = np.append(step_x, t[-1] + 1)
    ax.line(step_x, np.repeat(np.asarray(picks) + 0.5, 2), LINE)
    if picks_b is not None:
        ax.line(step_x, np.repeat(np.asarray(picks_b) + 0.5, 2), LINE_B, 1)
    if flagged is not None and source_frames is not None and np.any(flagged):
        top = max(int(np.max(flagged)), 1)
        for s, n in zip(np.asarray(source_frames)[flagged > 0], flagged[flagged > 0]):
            y = int(ax.Y(s + 0.5))
            shade = tuple(int(c * (0.35 + 0.65 * n / top)) for c in FLAG)
            cv2.line(ax.img, (ax.ml - 22, y), (ax.ml - 14, y), shade, 2)
        text(ax.img, "flags", (ax.ml - 18, ax.mt - 6), 0.33, FLAG, "centre")
    return ax.finish()


def plot_cost(target_frames, cost, threshold=None, stretches=(), jumps=(), cost_b=None,
              size=(1000, 240), ylabel: str = "pose cost") -> np.ndarray:
    """Pose cost per target frame (or another per-frame value, ``ylabel``), the peak threshold
    dashed, stretches and jumps marked."""
    t = np.asarray(target_frames)
    curves = [np.nan_to_num(np.asarray(c, dtype=np.float64)) for c in (cost, cost_b) if c is not None]
    top = max(max(float(np.percentile(c, 99.5)) for c in curves) * 1.1,
              (threshold or 0) * 1.25, 1e-6)
    ax = Axes(size, (t[0], t[-1] + 1), (0, top), "target frame", ylabel, integer_y=False)
    for first, last, label in stretches:
        ax.span(first, last, STRETCH, label)
    ax.jump_marks([j for j, _ in jumps], ["" for _ in jumps])
    colours = (LINE, LINE_B)
    for c, colour in zip(curves, colours):
        ax.line(np.asarray(t) + 0.5, c, colour, 1)
    if threshold is not None:
        ax.hline(threshold, (90, 90, 240), f"peak threshold {threshold:.2f}")
    return ax.finish()
