"""The report: an offline HTML page checked in headless Chromium, a PNG and a preview movie."""

import shutil
from pathlib import Path

import cv2
import pytest

from test_render import shot  # noqa: F401  (the fixture: plates, stages, a remap)

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def test_report_files(shot, cli):  # noqa: F811
    d, _ = shot
    code, out, err = cli("report", d / "remap.usda", "-o", d / "report.html", "--png", d / "report.png",
                         "--movie", d / "preview.mp4")
    assert code == 0, err
    text = (d / "report.html").read_text()
    assert "http://" not in text and "https://" not in text  # nothing fetched: works offline
    assert cv2.imread(str(d / "report.png")) is not None
    cap = cv2.VideoCapture(str(d / "preview.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    from usdsprite.formats.remap import read_remap_stage
    assert n == len(read_remap_stage(d / "remap.usda").target_frames)


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium package")
def test_report_page_in_chromium(shot, cli):  # noqa: F811
    from playwright.sync_api import sync_playwright
    d, _ = shot
    assert cli("report", d / "remap.usda", "-o", d / "report.html")[0] == 0
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        page = browser.new_page()
        requests = []
        page.on("request", lambda r: requests.append(r.url))
        page.goto((d / "report.html").as_uri())
        for image in ("plot", "cost", "sheet"):
            size = page.evaluate(f"[document.getElementById('{image}').naturalWidth, "
                                 f"document.getElementById('{image}').complete]")
            assert size[0] > 100 and size[1], image
        assert page.locator("#jumps").inner_text().isdigit()
        assert page.locator("#settings tr").count() > 10
        browser.close()
    assert all(u.startswith(("file:", "data:")) for u in requests)
