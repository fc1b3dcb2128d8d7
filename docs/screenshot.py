"""The README's picture of the report: ``python docs/screenshot.py PAGE.html OUT.png``.

Headless Chromium (Debian's ``chromium``, driven by Playwright) shows the page at 1280 px
wide; the picture is its first 1280 x 1300 pixels (warnings, counts, both plots), as a
supervisor first sees it.
"""

import shutil
import sys
from pathlib import Path

from playwright.sync_api import sync_playwright


def screenshot(page_path: Path, out: Path, height: int = 1300) -> None:
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True,
                                    args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1280, "height": height})
        page.goto(page_path.resolve().as_uri())
        page.screenshot(path=str(out), clip={"x": 0, "y": 0, "width": 1280, "height": height})
        browser.close()


if __name__ == "__main__":
    screenshot(Path(sys.argv[1]), Path(sys.argv[2]))
