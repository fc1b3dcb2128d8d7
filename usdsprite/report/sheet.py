"""The report as one PNG page a supervisor reads on its own (drawn with OpenCV).

A header (the shot, its files, the counts, the warnings and the advice, each wrapped to the
page), then labelled sections one under the other. Images are laid out in rows as wide as
the page, each row scaled to exactly fill it, so there is no dead space; everything stands
on the report's background.
"""

from __future__ import annotations

import cv2
import numpy as np

from usdsprite.report.plots import BG, FG, FONT, text

WARN = (90, 170, 255)    # BGR orange: the warnings
ADVICE = (170, 230, 170)  # BGR pale green: why, and what would help
GAP = 8


def _wrapped(s: str, width: int, scale: float) -> list[str]:
    """``s`` in lines no wider than ``width`` pixels at ``scale``."""
    lines, line = [], ""
    for word in s.split():
        trial = f"{line} {word}".strip()
        if line and cv2.getTextSize(trial, FONT, scale, 1)[0][0] > width:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])


class Sheet:
    """A page ``width`` pixels wide, built top to bottom."""

    def __init__(self, width: int = 1000):
        self.width = width
        self.parts: list[np.ndarray] = []

    def lines(self, items: list[str], colour=FG, scale: float = 0.5, bullet: str = "") -> None:
        """Wrapped text lines, each item its own paragraph (``bullet`` before its first line)."""
        step = int(34 * scale) + 4
        rows = []
        for item in items:
            wrapped = _wrapped(item, self.width - 2 * GAP - 20, scale)
            rows += [(bullet if k == 0 else " " * len(bullet)) + w for k, w in enumerate(wrapped)]
        if not rows:
            return
        img = np.full((step * len(rows) + GAP, self.width, 3), BG, np.uint8)
        for k, row in enumerate(rows):
            text(img, row, (GAP, step * (k + 1)), scale, colour)
        self.parts.append(img)

    def title(self, s: str) -> None:
        img = np.full((44, self.width, 3), BG, np.uint8)
        cv2.putText(img, s, (GAP, 32), FONT, 0.9, FG, 2, cv2.LINE_AA)
        self.parts.append(img)

    def section(self, label: str) -> None:
        """A labelled band across the page."""
        img = np.full((34, self.width, 3), BG, np.uint8)
        cv2.rectangle(img, (0, 6), (self.width - 1, 33), (55, 55, 55), -1)
        text(img, label, (GAP, 26), 0.6, FG)
        self.parts.append(img)

    def image(self, img: np.ndarray) -> None:
        """One image, scaled to the page's width."""
        self.rows([img], per_row=1)

    def rows(self, images: list[np.ndarray], per_row: int) -> None:
        """``images`` ``per_row`` to a row, each row scaled to fill the page's width."""
        for a in range(0, len(images), per_row):
            row = images[a:a + per_row]
            h = max(x.shape[0] for x in row)
            row = [cv2.resize(x, (max(1, round(x.shape[1] * h / x.shape[0])), h)) for x in row]
            gap = np.full((h, GAP, 3), BG, np.uint8)
            joined = np.concatenate(sum(([x, gap] for x in row), [])[:-1], axis=1)
            k = self.width / joined.shape[1]
            if per_row > 1 and len(row) < per_row:  # a short last row keeps its neighbours' scale
                k = min(k, self.width / (joined.shape[1] * per_row / len(row)))
            scaled = cv2.resize(joined, (min(self.width, round(joined.shape[1] * k)), max(1, round(h * k))),
                                interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR)
            pad = np.full((scaled.shape[0] + GAP, self.width, 3), BG, np.uint8)
            pad[:scaled.shape[0], :scaled.shape[1]] = scaled
            self.parts.append(pad)

    def render(self) -> np.ndarray:
        return np.concatenate(self.parts, axis=0)
