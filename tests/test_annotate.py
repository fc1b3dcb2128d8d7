"""The annotator end to end in headless Chromium (Debian's package), driven by Playwright."""

import contextlib
import json
import threading

import cv2
import numpy as np
import pytest

from conftest import launch_chromium, needs_chromium, shared_path
from usdsprite.core.skeleton import HUMAN15

pytestmark = needs_chromium


def test_click_joints_mark_occlusion_save_and_track(annotate_server, tmp_path, cli, annotate_footage):
    from playwright.sync_api import sync_playwright
    url, notes, token = annotate_server
    clicks = [(100 + 25 * i, 60 + 15 * i) for i in range(15)]  # image pixels
    with sync_playwright() as p:
        browser = launch_chromium(p)
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.goto(f"{url}/?token={token}")
        page.wait_for_selector("body[data-ready='1']")
        assert page.evaluate("document.getElementById('frameNo').textContent") == "1001"
        box = page.locator("#view").bounding_box()
        scale = box["width"] / 640
        for x, y in clicks:
            page.mouse.click(box["x"] + x * scale, box["y"] + y * scale)
        assert page.locator(".joint.done").count() == 15
        page.click("#useFrame")
        page.fill("#occFrom", "1004")
        page.fill("#occTo", "1006")
        page.select_option("#occJoint", "l_wrist")
        page.click("#addOcc")
        page.click("#track")
        page.wait_for_function("document.getElementById('status').textContent.startsWith('tracked')")
        # the tracked skeleton follows the pattern sliding right by 2 px a frame
        page.fill("#scrub", "5")
        page.dispatch_event("#scrub", "input")
        tracked = page.evaluate("window.annotator.tracked")
        png = page.locator("#view").screenshot()
        browser.close()
    init = json.loads((notes / "init.json").read_text())
    assert init["frame"] == 1001
    got = np.array([init["joints"][n] for n in HUMAN15.names])
    np.testing.assert_allclose(got, clicks, atol=1.0)
    assert (notes / "occluded.txt").read_text().split() == ["l_wrist:1004-1006"]
    pos = np.array(tracked["positions"])
    lw = HUMAN15.index("l_wrist")
    others = [j for j in range(15) if j != lw]
    np.testing.assert_allclose(pos[5, others] - pos[0, others], [[10, 0]] * 14, atol=0.5)
    assert len(png) > 1000
    # what the page saved is what `track --annotations` reads
    code, _, err = cli("track", annotate_footage, "--annotations", notes, "-o", tmp_path / "src.usda")
    assert code == 0, err


def test_server_refuses_tracking_without_a_start(annotate_server):
    import urllib.error
    import urllib.request
    url, _, token = annotate_server
    req = urllib.request.Request(url + "/api/track", data=b"{}", method="POST", headers={
        "Content-Type": "application/json", "X-Usdsprite-Token": token})
    with pytest.raises(urllib.error.HTTPError) as info:
        urllib.request.urlopen(req)
    assert info.value.code == 400
    assert "save the joints of one frame first" in info.value.read().decode()
    info.value.close()
    with urllib.request.urlopen(f"{url}/api/frame/1003.jpg?token={token}") as r:
        assert r.headers["Content-Type"] == "image/jpeg"


@pytest.mark.shared
def test_the_model_proposes_the_joints_and_the_user_corrects_one(tmp_path):
    """On a real frame (treadmill clip 27) the page shows the landmark model's joints; the
    user fixes one of them and saves: init.json holds the proposal with that one changed."""
    from usdsprite.importers import import_openpose
    app, srv, _ = _treadmill_annotator(tmp_path, 6)
    det = import_openpose(shared_path("video", "treadmill", "openpose_json_27")).on(HUMAN15)  # JSON 0: frame 3
    with _page(srv, app) as page:
        proposed = _propose_and_move(page, 3, "l_wrist", (300, 400))
        assert page.locator(".joint.done").count() == 15
        _save(page)
    assert np.median(np.linalg.norm(proposed - det.positions[0], axis=1)) < 12  # near OpenPose's
    init = json.loads((tmp_path / "notes" / "init.json").read_text())
    got = np.array([init["joints"][n] for n in HUMAN15.names])
    lw = HUMAN15.index("l_wrist")
    np.testing.assert_allclose(got[lw], [300, 400], atol=1.0)
    others = [j for j in range(15) if j != lw]
    np.testing.assert_allclose(got[others], proposed[others], atol=0.01)


@pytest.mark.shared
def test_feet_proposed_corrected_and_tracked(tmp_path, cli):
    """``annotate --detail body+feet`` on real frames (treadmill clip 27): the model proposes
    the body and the feet, the user moves a toe, the start is saved with every joint and the
    page tracks at that level; a start with the body's joints alone is taken too (the feet
    are the model's), and `track --annotations --detail body+feet` reads what was saved."""
    from usdsprite.core.skeleton import human_topology
    feet = human_topology("body+feet")
    app, srv, plates = _treadmill_annotator(tmp_path, 8, "body+feet")
    with _page(srv, app) as page:
        assert page.locator(".joint").count() == feet.n_joints
        proposed = _propose_and_move(page, 3, "r_toe", (250, 600))
        assert proposed.shape == (feet.n_joints, 2)
        assert page.locator(".joint.done").count() == feet.n_joints
        page.click("#track")
        page.wait_for_function("document.getElementById('status').textContent.startsWith('tracked')")
        tracked = np.array(page.evaluate("window.annotator.tracked.positions"))
        # a later frame given the body alone: taken as a key (its feet are the model's)
        page.fill("#scrub", "6")
        page.dispatch_event("#scrub", "input")
        page.evaluate("window.annotator.clicks[6] = window.annotator.tracked.positions[6]"
                      ".slice(0, 15)")
        page.click("#addKey")
        assert page.evaluate("document.getElementById('status').textContent") == "correction on frame 6"
        _save(page)
    init = json.loads((tmp_path / "notes" / "init.json").read_text())
    assert list(init["joints"]) == list(feet.names)
    np.testing.assert_allclose(init["joints"]["r_toe"], [250, 600], atol=1.0)
    assert tracked.shape == (8, feet.n_joints, 2)
    np.testing.assert_allclose(tracked[3, feet.index("r_toe")], init["joints"]["r_toe"], atol=0.01)
    key = json.loads((tmp_path / "notes" / "key_0006.json").read_text())
    assert list(key["joints"]) == list(HUMAN15.names)
    out = tmp_path / "src.usda"
    code, _, err = cli("track", plates, "--annotations", tmp_path / "notes",
                       "--detail", "body+feet", "-o", out)
    assert code == 0, err
    code, text, _ = cli("inspect", out)
    assert "level body+feet" in text


def _propose_and_move(page, frame: int, joint: str, xy) -> np.ndarray:
    """On the page: go to ``frame``, have the model propose its joints, click ``joint`` at
    ``xy`` (pixels of the 720 x 720 frame) and use the frame; the proposal, as proposed."""
    page.fill("#scrub", str(frame))
    page.dispatch_event("#scrub", "input")
    page.click("#propose")
    page.wait_for_function("document.getElementById('status').textContent.startsWith('proposed')")
    proposed = np.array(page.evaluate(f"window.annotator.clicks[{frame}]"))
    page.click(f".joint[data-joint='{joint}']")
    box = page.locator("#view").bounding_box()
    page.mouse.click(box["x"] + xy[0] * box["width"] / 720, box["y"] + xy[1] * box["height"] / 720)
    page.click("#useFrame")
    return proposed


def _treadmill_annotator(tmp_path, frames: int, detail: str = "body"):
    """The annotator serving treadmill clip 27's first ``frames`` frames (as PNGs) in a
    thread: (annotator, server, the plates' pattern)."""
    from usdsprite.annotate.server import Annotator, serve
    cap = cv2.VideoCapture(str(shared_path("video", "treadmill", "27_Tennage_Hooligan.mp4")))
    plates = tmp_path / "plates"
    plates.mkdir()
    for i in range(frames):
        ok, img = cap.read()
        cv2.imwrite(str(plates / f"plate.{i:04d}.png"), img)
    cap.release()
    app = Annotator(plates / "plate.####.png", tmp_path / "notes", detail=detail)
    srv = serve(app, 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return app, srv, plates / "plate.####.png"


@contextlib.contextmanager
def _page(srv, app):
    """The annotator's page in Chromium, ready; the browser closed and the server stopped after."""
    from playwright.sync_api import sync_playwright
    try:
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.goto(f"http://127.0.0.1:{srv.server_address[1]}/?token={app.token}")
            page.wait_for_selector("body[data-ready='1']")
            yield page
            browser.close()
    finally:
        srv.shutdown()
        srv.server_close()


def _save(page) -> None:
    page.click("#save")
    page.wait_for_function("document.getElementById('status').textContent.startsWith('saved')")
