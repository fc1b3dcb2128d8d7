"""Steering a match: the steering file, the session's checks and re-matches, saving (the
farm's command remakes the saved remap byte for byte), approving, the page's door over raw
sockets, and the page itself in Debian's Chromium."""

import json
import shlex
import shutil
import threading
from pathlib import Path

import numpy as np
import pytest

from conftest import launch_chromium, needs_chromium
from test_annotate_door import request
from test_render import _poses, shot  # noqa: F401  (the fixture: plates, stages, a remap)
from test_takes import takes  # noqa: F401  (two takes of CMU captures and a target)
from usdsprite import errors
from usdsprite.formats.remap import read_remap_stage
from usdsprite.match import MatchSettings
from usdsprite.steer import steering
from usdsprite.steer.session import Session
from usdsprite.web.door import Refused



def _files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture
def server(shot):  # noqa: F811
    """The steering page's server on the constructed shot, in a thread: (address, token, session, folder)."""
    from usdsprite.steer.server import close, serve
    d, _ = shot
    app = Session(d / "remap.usda")
    srv = serve(app, 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{srv.server_address[1]}", srv.token, app, d
    srv.shutdown()
    close(srv)


def _post(url, token, path, doc):
    status, body = request(url, "POST", path, json.dumps(doc).encode(), {
        "Content-Type": "application/json", "X-Usdsprite-Token": token})
    return status, json.loads(body)


# --- the steering file -----------------------------------------------------------------------
def test_a_steering_file_holds_the_settings_whole(tmp_path):
    s = MatchSettings(pins=((1003, 30),), exclude=((8, 12),), joint_weights=(("l_ankle", 0.0),),
                      jump_penalty=0.8, max_skip=2)
    path = steering.write_steering(tmp_path / "shot.steering.json", s)
    assert steering.read_steering(path) == s
    doc = json.loads(path.read_text())
    assert doc["pins"] == [[1003, 30]] and doc["settings"]["max_skip"] == 2
    assert "pins" not in doc["settings"]
    assert path.read_text().splitlines()[2] == ' "pins": [[1003, 30]],'  # a key a line: diffs read


@pytest.mark.parametrize("text, said", [
    ("{not json", "not a steering file (JSON)"),
    ('{"pins": []}', '"usdsprite_steering": 1'),
    ('{"usdsprite_steering": 1, "pinz": []}', "unknown steering key 'pinz'"),
    ('{"usdsprite_steering": 1, "pins": [], "settings": {"pins": []}}', "given twice"),
    ('{"usdsprite_steering": 1, "settings": {"jump_penalty": -1}}', "jump_penalty must be >= 0"),
    ('{"usdsprite_steering": 1, "settings": {"jump_penalti": 1}}', "unknown match settings"),
])
def test_a_bad_steering_file_is_one_line_naming_it(tmp_path, text, said):
    path = tmp_path / "s.steering.json"
    path.write_text(text)
    with pytest.raises(errors.InputError) as info:
        steering.read_steering(path)
    assert said in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_match_with_steering_takes_no_settings_beside_it(shot, cli):  # noqa: F811
    d, _ = shot
    steering.write_steering(d / "s.json", MatchSettings(refine=False))
    before = _files(d)
    code, _, err = cli("match", "--source", d / "src.usda", "--target", d / "tgt.usda", "-o",
                       d / "remap.usda", "--steering", d / "s.json", "--jump-penalty", "1")
    assert code == errors.EXIT_USAGE
    assert "--jump-penalty: the steering file" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("match", "--source", d / "src.usda", "--target", d / "tgt.usda", "-o",
                       d / "remap.usda", "--steering", d / "missing.json")
    assert code == errors.EXIT_INPUT and "no such steering file" in err
    assert _files(d) == before


# --- the session -------------------------------------------------------------------------------
def test_term_costs_split_the_pose_cost_exactly():
    from usdsprite.match.features import cost_reference, pose_features, term_costs, term_names
    a, b = _poses(6, 0), _poses(7, 3)
    for s in (MatchSettings(), MatchSettings(angle_weight=1, ratio_weight=0.5, joint_weights=(("l_wrist", 0),))):
        fa, fb = pose_features(a, s), pose_features(b, s)
        ref = cost_reference(fa, fb)
        for i, j in ((0, 0), (3, 5), (5, 1)):
            np.testing.assert_allclose(term_costs(fa, i, fb, j).sum(), ref[i, j], rtol=1e-12)
        assert len(term_names(a.topology, s)) == fa.values.shape[1]


BAD_STEERING = {
    "a pin outside the shot": ({"pins": [[5000, 3]]}, "target frame 5000 is not in the shot"),
    "a pin outside the source": ({"pins": [[1003, 400]]}, "source frame 400 is outside take"),
    "a pin of a take there is not": ({"pins": [[1003, 4, "nope"]]}, "no take 'nope'"),
    "a pin of a fraction": ({"pins": [[1003, 4.5]]}, "must be a whole number"),
    "a pin of true": ({"pins": [[True, 4]]}, "must be a whole number"),
    "a pin twice": ({"pins": [[1003, 4], [1003, 5]]}, "pinned twice"),
    "an exclude backwards": ({"exclude": [[20, 10]]}, "the first frame comes after the last"),
    "a weight too big": ({"joint_weights": [["head", 3]]}, "outside 0-2"),
    "a weight of a joint there is not": ({"joint_weights": [["tail", 1]]}, "a joint of the skeleton"),
    "a price below 0": ({"settings": {"jump_penalty": -0.1}}, "outside 0-10"),
    "a setting not steered here": ({"settings": {"max_skip": 8}}, "is not steered here"),
    "an unknown field": ({"delete": True}, "unknown field 'delete'"),
    "pins not a list": ({"pins": "1003=4"}, "must be lists"),
    "everything excluded": ({"exclude": [[1, 40]]}, "the match cannot honour this"),
}


@pytest.mark.parametrize("what", BAD_STEERING)
def test_every_steering_value_is_checked(shot, what):  # noqa: F811
    d, _ = shot
    app = Session(d / "remap.usda")
    doc, said = BAD_STEERING[what]
    with pytest.raises(Refused) as info:
        app.rematch(doc)
    assert said in str(info.value), str(info.value)


def test_rematch_honours_pins_and_excludes_and_why_explains_the_pick(shot):  # noqa: F811
    d, _ = shot
    app = Session(d / "remap.usda")
    state = app.state()
    assert state["result"]["picks"] == app.opened.tolist()
    res = app.rematch({"pins": [[1005, 33]], "exclude": [[6, 15]]})
    frames = np.array(state["source"]["frame"])[res["picks"]]
    assert frames[4] == 33
    assert not ((frames >= 6) & (frames <= 15)).any()
    why = app.why({"i": 4, "pick": res["picks"][4], "pins": [[1005, 33]], "exclude": [[6, 15]]})
    assert why["pick"]["frame"] == 33
    assert abs(sum(c for _, c in why["split"]) - why["pick"]["cost"]) < 1e-3
    cands = why["candidates"]
    assert len(cands) == 5 and [c["cost"] for c in cands] == sorted(c["cost"] for c in cands)
    assert all(not 6 <= c["frame"] <= 15 for c in cands)  # excluded frames are no candidates
    # the target is source frames 6-15 and 31-38: target 1005 is source 10, excluded; the best
    # left are its neighbours outside the range
    assert cands[0]["frame"] in (5, 16)
    assert len(app.source_jpeg(res["picks"][0])) > 500


def test_save_then_the_recorded_command_remakes_the_remap_byte_for_byte(shot, cli, monkeypatch):  # noqa: F811
    d, _ = shot
    before = (d / "remap.usda").read_bytes()
    app = Session(d / "remap.usda")
    doc = {"pins": [[1003, 30]], "exclude": [[8, 12]], "joint_weights": [["l_wrist", 0.5]],
           "settings": {"jump_penalty": 0.8}}
    out = app.save({**doc, "revision": app.revision})
    assert (d / "remap.undo.usda").read_bytes() == before  # the remap it replaced, kept
    saved = (d / "remap.usda").read_bytes()
    remap = read_remap_stage(d / "remap.usda")
    assert remap.settings["pins"] == [[1003, 30]] and remap.settings["jump_penalty"] == 0.8
    assert remap.source_frames[2] == 30
    assert steering.read_steering(d / "remap.steering.json") == MatchSettings.from_dict(remap.settings)
    assert out["command"] == ("usdsprite match --source src.usda --target tgt.usda -o remap.usda "
                              "--steering remap.steering.json")
    # the farm runs the recorded command in the remap's folder
    (d / "remap.usda").unlink()
    monkeypatch.chdir(d)
    code, _, err = cli(*shlex.split(out["command"])[1:])
    assert code == 0, err
    assert (d / "remap.usda").read_bytes() == saved
    # and from anywhere else, with other spellings of the paths
    monkeypatch.chdir(d.parent)
    code, _, err = cli("match", "--source", d / "src.usda", "--target", f"{d.name}/./tgt.usda", "-o",
                       d / "remap.usda", "--steering", d / "remap.steering.json")
    assert code == 0, err
    assert (d / "remap.usda").read_bytes() == saved


def test_a_second_page_cannot_overwrite_the_first_unseen(shot):  # noqa: F811
    d, _ = shot
    a, b = Session(d / "remap.usda"), Session(d / "remap.usda")
    a.save({"pins": [[1003, 30]], "revision": a.revision})
    after_a = _files(d)
    with pytest.raises(Refused) as info:
        b.save({"pins": [[1004, 20]], "revision": b.revision})
    assert info.value.status == 409 and "changed since this page loaded it" in str(info.value)
    with pytest.raises(Refused):
        b.approve({"revision": b.revision})
    assert _files(d) == after_a  # nothing written, the first page's save kept
    # a page that loaded after the save goes on from it
    c = Session(d / "remap.usda")
    assert c.state()["steering"]["pins"] == [[1003, 30]]


def test_approval_is_recorded_shown_and_lost_when_matched_again(shot, cli):  # noqa: F811
    d, _ = shot
    app = Session(d / "remap.usda")
    code, out, _ = cli("inspect", d / "remap.usda")
    assert "approved    no" in out
    checked = cli("check", d / "remap.usda")
    got = app.approve({"revision": app.revision, "by": "Ada Supervisor"})["approval"]
    code, out, _ = cli("inspect", d / "remap.usda")
    assert code == 0 and f"approved    by Ada Supervisor on {got['at']}" in out
    code, out, _ = cli("inspect", "--json", d / "remap.usda")
    ap = json.loads(out)["remap"]["approval"]
    assert ap["holds"] and ap["settings_sha256"] == got["settings_sha256"]
    assert cli("check", d / "remap.usda") == checked  # USD's validators say what they said before
    # an approval survives a save of the same picks only if nothing changed: a new match loses it
    app.save({"pins": [[1003, 30]], "revision": app.revision})
    approval = steering.approval_of(d / "remap.usda")
    assert approval is None  # the saved remap is a new file: not approved
    shutil.copy(d / "remap.usda", d / "new.usda")
    app.approve({"revision": app.revision})
    # the approved remap with its picks edited by hand: the approval no longer holds
    from pxr import Sdf, Vt
    layer = Sdf.Layer.FindOrOpen(str(d / "remap.usda"))
    attr = layer.GetAttributeAtPath("/Sprite.sprite:remap:sourceFrames")
    attr.default = Vt.IntArray([int(x) + (k == 0) for k, x in enumerate(attr.default)])
    layer.Save()
    del layer
    assert steering.approval_of(d / "remap.usda")["holds"] is False
    code, out, _ = cli("inspect", d / "remap.usda")
    assert "NO LONGER HOLDS" in out


# --- the door ----------------------------------------------------------------------------------
def test_the_steering_door_refuses_what_the_annotators_does(server, capfd):
    url, token, app, d = server
    before = _files(d)
    port = url.rsplit(":", 1)[1]
    assert request(url, "GET", f"/?token={token}")[0] == 200
    assert request(url, "GET", "/")[0] == 400
    assert request(url, "GET", "/api/state")[0] == 400
    assert request(url, "GET", "/api/source/0.jpg")[0] == 400
    assert request(url, "GET", f"/api/state?token={token}", headers={"Host": "evil.example:80"})[0] == 400
    save = json.dumps({"pins": [[1003, 30]], "revision": app.revision}).encode()
    attempts = [
        {"Content-Type": "text/plain", "Origin": "http://evil.example"},
        {"Content-Type": "application/json", "Origin": "http://evil.example", "X-Usdsprite-Token": token},
        {"Content-Type": "text/plain", "X-Usdsprite-Token": token, "Origin": f"http://127.0.0.1:{port}"},
        {"Content-Type": "application/json", "X-Usdsprite-Token": "wrong"},
        {"Content-Type": "application/json", "X-Usdsprite-Token": token, "Host": f"localhost.evil:{port}"},
    ]
    capfd.readouterr()
    for headers in attempts:
        for path in ("/api/save", "/api/approve", "/api/rematch"):
            assert request(url, "POST", path, save, headers)[0] == 400, (path, headers)
    big = json.dumps({"pins": [[1003, 30]] * 200_000}).encode()
    assert len(big) > 1 << 20
    assert request(url, "POST", "/api/save", big, {"Content-Type": "application/json",
                                                   "X-Usdsprite-Token": token})[0] == 400
    for body in (b"[1]", b"{pins: 1}", b'{"pins": [[1003, NaN]]}', b'{"pins": [[1003, 1e400]]}'):
        assert request(url, "POST", "/api/save", body, {"Content-Type": "application/json",
                                                        "X-Usdsprite-Token": token})[0] == 400, body
    status, doc = _post(url, token, "/api/save", {"pins": [[1003, 999]], "revision": app.revision})
    assert status == 400 and "outside take" in doc["error"]
    status, doc = _post(url, token, "/api/save", {"pins": [[1003, 30]], "revision": "stale"})
    assert status == 409 and "changed since this page loaded it" in doc["error"]
    status, doc = _post(url, token, "/api/approve", {"revision": app.revision, "by": "x" * 81})
    assert status == 400
    assert _files(d) == before
    err = capfd.readouterr().err
    assert "Traceback" not in err
    assert all(line.startswith("steer: refused") for line in err.strip().splitlines()), err


def test_the_server_saves_and_approves_through_the_door(server, cli):
    url, token, app, d = server
    status, state = _post(url, token, "/api/rematch", {"pins": [[1003, 30]]})
    assert status == 200
    status, doc = _post(url, token, "/api/save", {"pins": [[1003, 30]], "revision": app.revision})
    assert status == 200 and doc["revision"] == steering.file_hash(d / "remap.usda")
    status, doc = _post(url, token, "/api/approve", {"revision": doc["revision"]})
    assert status == 200 and doc["approval"]["holds"]
    assert "approved    by" in cli("inspect", d / "remap.usda")[1]


# --- the page ----------------------------------------------------------------------------------
def _watched(page, url):
    """Console errors and any request that leaves this server, as they come."""
    problems = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("request", lambda r: problems.append(f"network: {r.url}")
            if not r.url.startswith((url, "data:", "blob:")) else None)
    return problems


def _pin_exclude_rematch(page):
    """Pin the frame shown through its third candidate, drag an exclude over the pick plot's
    upper quarter, re-match: (the pin, the exclude) the page made."""
    page.wait_for_selector(".candidate")
    pick = page.evaluate("window.steer.history[0].result.picks[window.steer.i]")
    n = page.locator(".candidate").count()
    k = next(k for k in range(n) if int(page.locator(".candidate").nth(k).get_attribute("data-index")) != pick)
    page.locator(".candidate").nth(k).click()
    box = page.locator("#pickPlot").bounding_box()
    x = box["x"] + box["width"] * 0.8
    page.mouse.move(x, box["y"] + box["height"] * 0.10)
    page.mouse.down()
    page.mouse.move(x, box["y"] + box["height"] * 0.2, steps=4)
    page.mouse.up()
    steer = page.evaluate("window.steer.steer")
    assert len(steer["pins"]) == 1 and len(steer["exclude"]) == 1, steer
    page.click("#rematch")
    page.wait_for_function("document.getElementById('status').textContent.startsWith('re-matched')")
    return steer["pins"][0], steer["exclude"][0]


@needs_chromium
def test_the_page_pins_excludes_rematches_undoes_saves_and_approves(server):
    from playwright.sync_api import sync_playwright
    url, token, app, d = server
    with sync_playwright() as p:
        browser = launch_chromium(p)
        page = browser.new_page(viewport={"width": 1300, "height": 1000})
        problems = _watched(page, url)
        page.goto(f"{url}/?token={token}")
        page.wait_for_selector("body[data-ready='1']")
        for _ in range(3):
            page.keyboard.press("ArrowRight")
        assert page.locator("#frameNo").text_content() == "1004"
        page.wait_for_function("window.steer.why && window.steer.why.i === 3")
        pin, exclude = _pin_exclude_rematch(page)
        assert pin[0] == 1004
        picks = page.evaluate("window.steer.history[1].result.picks")
        frames = [page.evaluate(f"window.steer.S.source.frame[{j}]") for j in picks]
        assert frames[3] == pin[1] and not any(exclude[0] <= f <= exclude[1] for f in frames)
        page.click("#undo")
        assert page.evaluate("window.steer.at") == 0 and page.evaluate("window.steer.steer.pins") == []
        page.click("#redo")
        assert page.evaluate("window.steer.steer.pins") == [pin]
        assert page.locator("#approve").is_disabled()  # what is shown is not what is saved
        page.click("#save")
        page.wait_for_function("document.getElementById('status').textContent.startsWith('saved')")
        page.click("#approve")
        page.wait_for_function("document.getElementById('status').textContent.startsWith('approved')")
        assert page.evaluate("window.steer.frameTimes.length") >= 3
        browser.close()
    assert problems == []
    remap = read_remap_stage(d / "remap.usda")
    assert remap.settings["pins"] == [pin] and remap.settings["exclude"] == [exclude]
    assert steering.approval_of(d / "remap.usda")["holds"]


@needs_chromium
def test_a_second_page_is_told_its_save_would_lose_an_edit(server):
    from playwright.sync_api import sync_playwright
    url, token, app, d = server
    with sync_playwright() as p:
        browser = launch_chromium(p)
        one, two = browser.new_page(), browser.new_page()
        for page in (one, two):
            page.goto(f"{url}/?token={token}")
            page.wait_for_selector("body[data-ready='1']")
        one.click("#save")
        one.wait_for_function("document.getElementById('status').textContent.startsWith('saved')")
        saved = (d / "remap.usda").read_bytes()
        two.click("#save")
        two.wait_for_function("document.getElementById('status').textContent.startsWith('not saved')")
        assert "changed since this page loaded it" in two.locator("#status").text_content()
        browser.close()
    assert (d / "remap.usda").read_bytes() == saved


# --- the demo in the page, and the farm --------------------------------------------------------
def _demo_copy(demo_output, tmp_path) -> Path:
    """The demo's stages and remap in a folder of their own (its footage, mattes and EXRs
    linked), so that saving does not touch the session's demo."""
    out, code, _, err = demo_output
    assert code == 0, err
    d = tmp_path / "demo"
    d.mkdir()
    for name in ("footage", "matte", "exr"):
        (d / name).symlink_to(out / name)
    for name in ("remap.usda", "remap.json", "source.usda", "target.usda"):
        shutil.copy(out / name, d / name)
    return d


def _plot_pixel(page, i, j):
    """Where target position ``i`` and library frame ``j`` are on the pick plot, on screen."""
    return page.evaluate("""([i, j]) => {
        const c = document.getElementById("pickPlot"), r = c.getBoundingClientRect();
        const x = plotX(c, i), y = plotY(c, j, -0.5, window.steer.S.source.frame.length - 0.5);
        return [r.left + x * r.width / c.width, r.top + y * r.height / c.height];
    }""", [i, j])


def test_the_demo_steered_in_the_page_and_remade_on_the_farm(demo_output, tmp_path, cli, monkeypatch):
    """The issue's own walk: open the demo's remap, pin one frame through a candidate,
    exclude a source range by dragging over it, re-match; the remap changes at those frames
    and near them only; Save; ``match --steering`` remakes it byte for byte; Approve, and
    ``inspect`` shows it. No console error, nothing from the network."""
    from playwright.sync_api import sync_playwright

    from usdsprite.steer.server import close, serve
    d = _demo_copy(demo_output, tmp_path)
    app = Session(d / "remap.usda", exr=str(d / "exr" / "sprite.####.exr"))
    srv = serve(app, 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{srv.server_address[1]}"
    old = app.opened.copy()
    n = len(old)
    # a stretch late in the shot that plays the source on, far from the pin: its source
    # frames are the ones excluded
    late = next(np.arange(t, t + 10) for t in range(int(n * 0.6), int(n * 0.9))
                if ((np.diff(old[t:t + 10]) >= 0) & (np.diff(old[t:t + 10]) <= 3)).all()
                and 8 <= old[t + 9] - old[t] <= 24)
    lo, hi = int(old[late].min()), int(old[late].max())
    try:
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            problems = _watched(page, url)
            page.goto(f"{url}/?token={srv.token}")
            page.wait_for_selector("body[data-ready='1']")
            page.fill("#scrub", "40")
            page.dispatch_event("#scrub", "input")
            page.wait_for_function("window.steer.why && window.steer.why.i === 40")
            page.wait_for_function("document.getElementById('shownFrom').textContent === '(rendered)'")
            page.wait_for_selector(".candidate")
            cands = page.locator(".candidate")
            k = next(k for k in range(cands.count())
                     if int(cands.nth(k).get_attribute("data-index")) != old[40]
                     and not lo - 2 <= int(cands.nth(k).get_attribute("data-index")) <= hi + 2)
            pinned = int(cands.nth(k).get_attribute("data-index"))
            cands.nth(k).click()
            x0, y0 = _plot_pixel(page, int(late[0]), hi)
            _, y1 = _plot_pixel(page, int(late[0]), lo)
            page.mouse.move(x0, y0 - 2)
            page.mouse.down()
            page.mouse.move(x0, y1 + 2, steps=5)
            page.mouse.up()
            steer = page.evaluate("window.steer.steer")
            page.click("#rematch")
            page.wait_for_function("document.getElementById('status').textContent.startsWith('re-matched')")
            new = np.array(page.evaluate("window.steer.history[1].result.picks"))
            moved = int(np.flatnonzero(new != old)[0])  # a frame whose pick is new: not rendered
            page.fill("#scrub", str(moved))
            page.dispatch_event("#scrub", "input")
            page.wait_for_function("document.getElementById('shownFrom').textContent === '(footage as filmed)'")
            page.screenshot(path=str(tmp_path / "steer.png"), full_page=True)
            page.click("#save")
            page.wait_for_function("document.getElementById('status').textContent.startsWith('saved')")
            page.click("#approve")
            page.wait_for_function("document.getElementById('status').textContent.startsWith('approved')")
            browser.close()
    finally:
        srv.shutdown()
        close(srv)
    assert problems == []
    frames = app.frame_of
    assert steer["pins"] == [[1041, int(frames[pinned])]]
    (a, b), = steer["exclude"]
    assert a <= frames[lo] and frames[hi] <= b
    assert new[40] == pinned
    assert not ((frames[new] >= a) & (frames[new] <= b)).any()
    # changed at the pin and where the excluded frames were shown, and near them only
    changed = np.flatnonzero(new != old)
    hit = np.flatnonzero((frames[old] >= a) & (frames[old] <= b))
    assert 40 in changed and set(hit) <= set(changed)
    def apart(frames):  # from the pin and from every frame that showed an excluded one
        return np.abs(np.asarray(frames)[:, None] - np.r_[40, hit][None, :]).min(axis=1)
    assert apart(changed).max() <= 30, (changed, hit)
    far = np.flatnonzero(apart(np.arange(n)) > 30)
    assert len(far) and (new[far] == old[far]).all()
    # the saved remap is what the page showed, and the farm's command remakes it
    saved = (d / "remap.usda").read_bytes()
    remap = read_remap_stage(d / "remap.usda")
    np.testing.assert_array_equal(remap.source_frames, frames[new])
    code, out, _ = cli("inspect", d / "remap.usda")
    assert "approved    by" in out and "NO LONGER" not in out
    shutil.copy(d / "remap.usda", tmp_path / "approved.usda")
    command = json.loads(json.dumps(remap.settings))  # recorded with the stage
    assert command["pins"] == steer["pins"]
    undo = (d / "remap.undo.usda").read_bytes()
    (d / "remap.usda").unlink()
    monkeypatch.chdir(d)
    from pxr import Sdf
    recorded = Sdf.Layer.OpenAsAnonymous(str(tmp_path / "approved.usda")).customLayerData["usdsprite"]["command"]
    code, _, err = cli(*shlex.split(recorded)[1:])
    assert code == 0, err
    # byte for byte: the remap as saved (the approval is the one thing Approve added after)
    assert (d / "remap.usda").read_bytes() == undo
    assert undo != saved
    assert len(set(undo.splitlines()) ^ set(saved.splitlines())) <= 14  # the approval's lines


@pytest.mark.slow
def test_the_farm_remakes_a_steered_shot_and_renders_approved_shots_only(shot, cli):  # noqa: F811
    """batch: a shot's steering file is matched as the page saved it (the same bytes), an
    unapproved shot is held (matched, not rendered) with --approved-only, an approved one
    renders."""
    d, _ = shot
    manifest = d / "shots.toml"
    body = """
[[shot]]
name = "sh010"
source = { stage = "src.usda" }
target = { stage = "tgt.usda" }
output = "out/sh010"
render = { chunk = 10 }
"""
    manifest.write_text(body)
    code, out, err = cli("batch", manifest)
    assert code == 0, out + err
    remap = d / "out" / "sh010" / "remap.usda"
    app = Session(remap)
    assert app.json_path == remap.with_suffix(".json")
    app.save({"pins": [[1003, 30]], "exclude": [[8, 12]], "revision": app.revision})
    saved, saved_json = remap.read_bytes(), remap.with_suffix(".json").read_bytes()
    exr = d / "out" / "sh010" / "exr"
    rendered = {p: p.stat().st_mtime_ns for p in exr.glob("*.exr")}
    assert len(rendered) == 18
    remap.unlink()
    manifest.write_text(body + 'steering = "out/sh010/remap.steering.json"\n')
    code, out, err = cli("batch", manifest, "--approved-only")
    assert code == 0, out + err
    assert remap.read_bytes() == saved and remap.with_suffix(".json").read_bytes() == saved_json
    assert "sh010: held, not rendered" in out and "is not approved" in out
    assert {p: p.stat().st_mtime_ns for p in exr.glob("*.exr")} == rendered  # not rendered again
    steering.approve(remap, "supervisor")
    code, out, err = cli("batch", manifest, "--approved-only")
    assert code == 0, out + err
    import OpenEXR
    picks = read_remap_stage(remap).source_frames
    assert picks[2] == 30
    for k, s in enumerate(picks.tolist()):  # every frame rendered from the approved picks
        assert OpenEXR.File(str(exr / f"sprite.{1001 + k:04d}.exr")).header()["usdsprite:sourceFrame"] == s
    assert steering.approval_of(remap)["holds"]  # the batch did not match it again
    # a steering file beside a match table of the shot's own is refused before anything runs
    manifest.write_text(body + 'steering = "out/sh010/remap.steering.json"\nmatch = { max_skip = 2 }\n')
    code, out, err = cli("batch", manifest)
    assert code == errors.EXIT_CHECK and "give 'steering' or a 'match' table, not both" in out + err


# --- a library of takes, and the command itself ---------------------------------------------
def test_a_library_is_steered_take_by_take(takes, tmp_path, cli, monkeypatch):  # noqa: F811
    d, walk, jumps, target = takes
    assert cli("library", walk, jumps, "-o", tmp_path / "takes.usda")[0] == 0
    assert cli("match", "--source", tmp_path / "takes.usda", "--target", target, "-o",
               tmp_path / "remap.usda")[0] == 0
    app = Session(tmp_path / "remap.usda")
    state = app.state()
    assert state["takes"] == ["walk", "jumps"]
    with pytest.raises(Refused) as info:
        app.rematch({"pins": [[1050, 100]]})
    assert "must name its take (of walk, jumps)" in str(info.value)
    doc = {"pins": [[1050, 100, "jumps"]], "exclude": [[40, 80, "walk"]]}
    res = app.rematch(doc)
    take, frame = np.array(state["source"]["take"]), np.array(state["source"]["frame"])
    picks = np.array(res["picks"])
    row = list(app.remap.target_frames).index(1050)
    assert (take[picks[row]], frame[picks[row]]) == (1, 100)
    assert not ((take[picks] == 0) & (frame[picks] >= 40) & (frame[picks] <= 80)).any()
    out = app.save({**doc, "revision": app.revision})
    assert "--source takes.usda" in out["command"]
    saved = (tmp_path / "remap.usda").read_bytes()
    remap = read_remap_stage(tmp_path / "remap.usda")
    assert remap.settings["pins"] == [[1050, 100, "jumps"]]
    monkeypatch.chdir(tmp_path)
    assert cli(*shlex.split(out["command"])[1:])[0] == 0
    assert (tmp_path / "remap.usda").read_bytes() == saved


def test_the_steer_command_prints_its_address_and_stops_cleanly(shot):  # noqa: F811
    import signal
    import subprocess
    import sys
    import urllib.request
    d, _ = shot
    exe = Path(sys.executable).parent / "usdsprite"
    proc = subprocess.Popen([str(exe), "steer", str(d / "remap.usda")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"steering {d / 'remap.usda'} (18 target frames): open http://127.0.0.1:")
        address = line.split("open ")[1].split()[0]
        assert "?token=" in address and "remap.steering.json" in line
        base, token = address.split("/?token=")
        req = urllib.request.Request(f"{base}/api/state", headers={"X-Usdsprite-Token": token})
        with urllib.request.urlopen(req, timeout=30) as r:
            assert json.loads(r.read())["target"]["frames"][0] == 1001
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert err.strip() == "usdsprite: interrupted", err  # no traceback, no abort


def test_a_remap_that_is_no_remap_is_one_line(shot, cli):  # noqa: F811
    d, _ = shot
    before = _files(d)
    code, _, err = cli("steer", d / "src.usda")
    assert code == errors.EXIT_INPUT and "this is a skeleton stage, not a remap" in err
    assert len(err.strip().splitlines()) == 1
    assert _files(d) == before
