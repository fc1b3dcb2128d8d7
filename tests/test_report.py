"""The report: what a supervisor must see, checked in headless Chromium as it is shown; the
review behind its warnings (shared with ``match``), on constructed costs; a comparison."""

import base64
import html
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import OpenImageIO as oiio
import pytest

from conftest import launch_chromium, needs_chromium
from test_render import _poses, shot  # noqa: F401  (the fixture: plates, stages, a remap)
from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import FLAGGED_CONFIDENCE, SkeletonSequence
from usdsprite.formats.remap import read_remap_stage, write_remap_stage
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.match import MatchSettings, match
from usdsprite.match.review import review_remap, stretches_above
from usdsprite.report import _window, thumbnail
from usdsprite.report.plots import JUMP, LINE, MARGINS, STRETCH, nice_ticks, plot_cost, plot_remap




def _images(html: str, container: str) -> list[np.ndarray]:
    """The inline PNGs inside the element with id ``container``."""
    start = html.index(f'id="{container}"')
    end = html.find("<h2>", start)
    part = html[start:end if end > 0 else None]
    return [cv2.imdecode(np.frombuffer(base64.b64decode(m), np.uint8), cv2.IMREAD_COLOR)
            for m in re.findall(r'src="data:image/(?:png|jpeg);base64,([^"]+)"', part)]


# --- the review: stretches, threshold, warnings -------------------------------------------

def test_stretches_above_the_threshold_merge_close_runs_worst_first():
    cost = np.ones(60)
    cost[10:15] = 5.0
    cost[16:18] = 4.0   # one frame below between: the same stretch
    cost[40:43] = 7.0
    frames = np.arange(1001, 1061)
    got = stretches_above(cost, frames, 3.0)
    assert [(s.first, s.last, s.peak_cost) for s in got] == [(1041, 1043, 7.0), (1011, 1018, 5.0)]
    assert got[1].length == 8 and got[1].peak == 10
    # a near-perfect remap: the floor (every limb 20 degrees off) keeps small costs quiet
    quiet = np.full(60, 0.01)
    quiet[30] = 0.45
    r = review_remap(frames, np.arange(60), quiet, _poses(60, 0), {})
    # the default weights: every limb's direction 20 degrees off costs 4 (2 - 2 cos 20)
    assert r.threshold == pytest.approx(4 * (2 - 2 * np.cos(np.radians(20))))
    assert r.stretches == [] and r.warnings == []


def test_review_warns_of_few_frames_used_bridged_frames_peaks_and_flags():
    source = _poses(90, 0)
    conf = source.confidence.copy()
    conf[[10, 11, 12, 13], :5] = FLAGGED_CONFIDENCE  # a third of the joints of the frames used
    source = SkeletonSequence(source.topology, source.frames, source.positions, conf, source.visible,
                              source.fps, source.image_size)
    picks = np.repeat([10, 11, 12, 13], 25)
    cost = np.ones(100)
    cost[50:60] = 9.0
    r = review_remap(np.arange(1001, 1101), picks, cost, source, {}, fallback_frames=[1020, 1021, 1022])
    text = "\n".join(r.warnings)
    assert "uses 4 of 90 source frames (4.4 %) for 100 target frames" in text
    assert "3 target frames have too few usable joints" in text and "1020-1022" in text
    assert "10 target frames cost more than 3.00 (median 1.00): 1051-1060" in text
    assert "33.3 % of the joints in the source frames used were flagged" in text
    assert len(r.warnings) == 4
    fine = review_remap(np.arange(1001, 1091), np.arange(90), np.ones(90), _poses(90, 0), {})
    assert fine.warnings == [] and fine.used_share == 1.0


def test_match_prints_the_warnings(tmp_path, cli):
    source = _poses(40, 0)
    write_skeleton_stage(source, tmp_path / "src.usda",
                         footage=Footage("plates/p.####.exr", (1, 40), (64, 48), 24.0))
    rng = np.random.default_rng(5)
    pos = source.positions[np.r_[0:20]].copy()
    pos[8:14] = rng.uniform(0, 64, (6, 15, 2))  # poses the source never makes
    pos[16:18] = np.nan                          # nobody there
    target = SkeletonSequence(source.topology, np.arange(1001, 1021), pos, np.ones((20, 15)),
                              np.isfinite(pos[..., 0]), 24, (64, 48))
    write_skeleton_stage(target, tmp_path / "tgt.usda")
    code, out, err = cli("match", "--source", tmp_path / "src.usda", "--target", tmp_path / "tgt.usda",
                         "-o", tmp_path / "remap.usda")
    assert code == 0, err
    lines = [x for x in err.splitlines() if x.startswith("usdsprite: warning:")]
    assert any("bridged by the time model, not matched: 1017-1018" in x for x in lines), err
    assert any(re.search(r"\d+ target frames cost more than [\d.]+ \(median [\d.]+\): 10", x)
               for x in lines), err
    assert all(str(tmp_path / "remap.usda") in x for x in lines)
    # inspect on the remap says the same
    code, out, _ = cli("inspect", tmp_path / "remap.usda")
    assert code == 0
    said = [x.split("warning: ", 1)[1].rsplit(" [", 1)[0] for x in lines]
    shown = [x[len("warning     "):] for x in out.splitlines() if x.startswith("warning ")]
    assert shown == said and "remap       20 target frames from" in out
    code, out, _ = cli("inspect", tmp_path / "src.usda")
    assert "remap " not in out and "warning " not in out


# --- plots --------------------------------------------------------------------------------

def test_axes_span_the_whole_source_and_marks_lie_on_both_plots():
    assert nice_ticks(1, 240, 8, integer=True).tolist() == [50, 100, 150, 200]
    assert nice_ticks(0, 1.3, 8).tolist() == pytest.approx([0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2])
    t = np.arange(1001, 1101)
    picks = np.r_[np.arange(1, 41), np.arange(1, 61)]  # frames 1-60 of a 240-frame source
    stretch, jump = [(1020, 1029, "W1")], [(1040, "J1")]
    remap = plot_remap(t, picks, (1, 240), [(1, 60)], stretch, jump)
    cost = plot_cost(t, np.r_[np.ones(19), np.full(10, 6.0), np.ones(71)], 3.0, stretch, jump)
    ml, mr, mt, mb = MARGINS
    for img in (remap, cost):
        w = img.shape[1]
        x = lambda f: int(ml + (f - 1001) / 100 * (w - ml - mr))  # noqa: E731
        col = lambda f: img[mt + 20:img.shape[0] - mb - 2, x(f) + 1]  # noqa: E731
        assert (col(1025) == STRETCH).all(axis=1).any() and not (col(1010) == STRETCH).all(axis=1).any()
        assert (img[mt - 9:mt, x(1040.5) - 1:x(1040.5) + 2] == JUMP).all(axis=2).any()
    # the y axis is the source's range (1-240), not the picks' (1-60): the line stays low
    rows = np.flatnonzero((remap == LINE).all(axis=2).any(axis=1))
    plot_h = remap.shape[0] - mt - mb
    assert rows.min() > mt + 0.6 * plot_h


# --- the page -----------------------------------------------------------------------------

def test_report_files_relative_paths_tiles_and_movies(shot, cli, tmp_path):  # noqa: F811
    d, _ = shot
    assert cli("render", d / "remap.usda", "-o", d / "exr" / "s.####.exr", "--start", "101")[0] == 0
    page = d / "pages" / "report.html"
    page.parent.write_text("a file where the folder should be")
    code, _, err = cli("report", d / "remap.usda", "-o", page, "--movie", d / "preview.webm")
    assert code == 4 and "is a file, not a folder" in err and not (d / "preview.webm").exists()
    page.parent.unlink()  # the folder itself is made by the report
    code, out, err = cli("report", d / "remap.usda", "-o", page, "--png", d / "report.png",
                         "--movie", d / "preview.webm", "--exr", d / "exr" / "s.####.exr")
    assert code == 0, err
    text = page.read_text()
    assert "http://" not in text and "https://" not in text  # nothing fetched: works offline
    assert str(d) not in text and 'href="../remap.usda"' not in text  # paths relative to the page
    assert 'href="../src.usda"' in text and 'src="../preview.webm"' in text
    remap = read_remap_stage(d / "remap.usda")
    # tiles before and after every jump, and at the peak of every worst stretch
    from usdsprite.report import _Remap
    rep = _Remap(d / "remap.usda")
    assert len(rep.review.jumps) >= 1
    assert text.count('class="tile jump"') == min(len(rep.review.jumps), 100)
    assert len(_images(text, "jump-tiles")) == min(len(rep.review.jumps), 100)
    assert text[text.index('id="jump-table"'):].split("</table>")[0].count("<tr>") == len(rep.review.jumps) + 1
    for k, j in enumerate(rep.review.jumps[:100].tolist()):
        assert (f"J{k + 1}: target {int(remap.target_frames[j])} -&gt; {int(remap.target_frames[j + 1])}, "
                f"source {int(remap.source_frames[j])} -&gt; {int(remap.source_frames[j + 1])}") in text
    # the rendered frames (numbered from 101 by --start), 8 of them
    strip = _images(text, "exr-strip")
    assert len(strip) == 8 and all(img.shape[0] == 240 for img in strip)
    assert "frame 101<" in text
    sheet = cv2.imread(str(d / "report.png"))
    assert sheet.shape[1] == 1000  # the plots' width, every row scaled to it
    assert (sheet == 0).all(axis=2).mean() < 0.001  # nothing black: it all stands on the background
    empty = (np.abs(sheet.astype(int) - 30).max(axis=2) < 4).all(axis=1)  # rows of background only
    runs = np.diff(np.flatnonzero(np.r_[True, ~empty, True])) - 1
    assert runs.max() <= 40 and empty.mean() < 0.2, (runs.max(), empty.mean())  # no dead space
    assert 'id="warnings-ok"' in text or "rendered frames are not" not in text
    # a frame of the sequence that shows another pick (an older render): warned at the top
    last = len(remap.target_frames) - 1
    assert remap.source_frames[last] != remap.source_frames[0]
    shutil.copy(d / "exr" / f"s.{101 + last:04d}.exr", d / "exr" / "s.0101.exr")
    assert cli("report", d / "remap.usda", "-o", page, "--exr", d / "exr" / "s.####.exr")[0] == 0
    top = html.unescape(page.read_text().split('id="counts"')[0])
    assert (f"not this remap's (an older render, or another remap's): frame 101 shows source frame "
            f"{remap.source_frames[last]}, the remap picks {remap.source_frames[0]}") in top
    for movie in (d / "preview.webm", d / "preview.mp4"):
        if movie.suffix == ".mp4":
            assert cli("report", d / "remap.usda", "-o", page, "--movie", movie)[0] == 0
            assert f'href="../{movie.name}"' in page.read_text() and "<video" not in page.read_text()
        cap = cv2.VideoCapture(str(movie))
        n = 0
        while cap.read()[0]:
            n += 1
        assert n == len(remap.target_frames)


def test_report_mistakes_name_the_next_step(shot, cli):  # noqa: F811
    d, _ = shot
    (d / "remap.json").write_text('{\n "target_frames": [\n  1,\n  2\n ],\n "source_frames": [1, 2]}\n')
    for argv, code, words in (
            ([d / "remap.json"], 3, "match's JSON remap, not a USD stage: give the remap stage"),
            ([d / "src.usda"], 3, "skeleton stage, not a remap: match it first"),
            ([d / "remap.usda", "--exr", d / "exr" / "s.exr"], 2, "--exr takes the rendered sequence's frame pattern"),
            ([d / "remap.usda", "--exr", d / "none" / "s.####.exr"], 3, "no rendered frame found"),
            ([d / "remap.usda", "--movie", d / "m.avi"], 2, "must end in .webm")):
        got, _, err = cli("report", *argv, "-o", d / "r.html")
        assert got == code and words in err and len(err.strip().splitlines()) == 1, err
        assert not (d / "r.html").exists()


def test_report_on_real_footage_crops_to_the_person_and_counts_flags(tmp_path, cli):
    """Treadmill clip 27 tracked with no clicks, clip 32's OpenPose detections as the target:
    every tile shows the tracked person filling its height, and the flag rate is the one the
    tracker listed (a few per cent: the far arm behind the body; it read 31 % when a
    landmark-confirmed joint with a poor flow check looked flagged), warned of by `match` and
    the report exactly when it passes 5 % (5.1 % of the joints of the frames used with the
    mirrored look of the landmark model, 4.0 % of all clip 27's; with one look it was under 5)."""
    from conftest import shared_path
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.report import SOURCE_COLOUR
    root = shared_path("video", "treadmill")
    assert cli("track", root / "27_Tennage_Hooligan.mp4", "-o", tmp_path / "src.usda")[0] == 0
    assert cli("import", "keypoints", root / "openpose_json_32", "--format", "openpose",
               "--footage", root / "32_SCUBA_Diver.mp4", "-o", tmp_path / "tgt.usda")[0] == 0
    code, _, match_err = cli("match", "--source", tmp_path / "src.usda", "--target", tmp_path / "tgt.usda",
                             "-o", tmp_path / "remap.usda")
    assert code == 0, match_err
    code, _, err = cli("report", tmp_path / "remap.usda", "-o", tmp_path / "report.html")
    assert code == 0, err
    text = tmp_path.joinpath("report.html").read_text()
    tiles = _images(text, "overview")
    assert len(tiles) == 8
    for tile in tiles:
        right = tile[:, tile.shape[1] // 2:]
        rows = np.flatnonzero((np.abs(right.astype(int) - SOURCE_COLOUR).sum(axis=2) < 60).any(axis=1))
        assert rows.max() - rows.min() > 0.6 * tile.shape[0]  # the person fills the crop
    source, _ = read_skeleton_stage(tmp_path / "src.usda")
    picks = np.searchsorted(source.frames, read_remap_stage(tmp_path / "remap.usda").source_frames)
    used = np.unique(picks)
    rate = 100 * source.flagged[used].sum() / (len(used) * source.n_joints)
    assert 0 < rate < 8, rate
    warned = f"{rate:.1f} % of the joints in the source frames used were flagged"
    assert (warned in html.unescape(text)) == (warned in match_err) == (rate > 5), (rate, match_err)


def test_tiles_are_cropped_to_the_figure():
    x0, y0, w, h = _window((600, 200, 660, 500), (1280, 720))
    assert h == pytest.approx(300 * 1.3) and w == pytest.approx(h * 0.75)
    assert (x0 + w / 2, y0 + h / 2) == pytest.approx((630, 350))
    wide = _window((100, 100, 500, 160), (1280, 720))  # a figure lying down: the width decides
    assert wide[2] == pytest.approx(400 * 1.3)
    # a joint tracked 30,000 px off: the crop stays near the image (not a 40,000 px canvas)
    wild = _window((600, 200, 30000, 500), (1280, 720))
    assert wild[2] <= 2 * 1280 * 1.3 + 1


def test_exr_thumbnails_match_oiiotool_through_the_ocio_view(tmp_path):
    """The strip's colour: the frame over mid grey through the config's default display and
    view, as oiiotool's --over and --ociodisplay give it."""
    rng = np.random.default_rng(3)
    alpha = np.zeros((60, 80, 1), np.float32)
    alpha[10:50, 20:60] = 1
    alpha[10:50, 60:70] = 0.5
    rgb = rng.uniform(0, 4, (60, 80, 3)).astype(np.float32) * alpha  # premultiplied, HDR
    path = tmp_path / "f.exr"
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(80, 60, 4, oiio.FLOAT)
    spec.attribute("oiio:ColorSpace", "lin_rec709_scene")
    assert out.open(str(path), spec)
    out.write_image(np.concatenate([rgb, alpha], axis=2))
    out.close()
    mine = thumbnail(oiio.ImageBuf(str(path)), "lin_rec709_scene", height=60)
    cfg = oiio.ColorConfig()
    display = cfg.getDefaultDisplayName()
    view = cfg.getDefaultViewName()
    oiiotool = Path(sys.executable).parent / "oiiotool"
    ref = tmp_path / "ref.png"
    subprocess.run([str(oiiotool), str(path), "--pattern", "constant:color=0.18,0.18,0.18,1", "80x60", "4",
                    "--over", "--ch", "R,G,B", "--ociodisplay:from=lin_rec709_scene", display, view,
                    "-d", "uint8", "-o", str(ref)], check=True)
    theirs = cv2.imread(str(ref))
    assert np.abs(mine.astype(int) - theirs.astype(int)).max() <= 1
    assert mine[30, 10].std() < 1 and mine[30, 40].std() > 0  # grey where empty, the frame where not


@needs_chromium
def test_report_page_shows_what_matters_in_chromium(demo_output, tmp_path):
    """The demo's page as a supervisor's browser shows it: warnings first, then the counts,
    plots, tiles, rendered frames and the movie, each visible on screen and not blank."""
    from playwright.sync_api import sync_playwright
    out, code, _, err = demo_output
    assert code == 0, err
    with sync_playwright() as p:
        browser = launch_chromium(p, "--autoplay-policy=no-user-gesture-required")
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        requests = []
        page.on("request", lambda r: requests.append(r.url))
        page.goto((out / "report.html").as_uri())
        page.wait_for_function("document.getElementById('movie').readyState >= 1", timeout=20000)
        shot_path = tmp_path / "page.png"
        page.screenshot(path=str(shot_path), full_page=True)
        screen = cv2.imread(str(shot_path))
        boxes = {}
        for sel in ("#warnings", "#advice", "#count-table", "#plot", "#cost", "#degrees", "#stretches", "#peak-tiles",
                    "#jump-tiles", "#overview", "#exr-strip", "#movie", "#settings"):
            loc = page.locator(sel)
            assert loc.is_visible(), sel
            box = loc.bounding_box()
            assert box["width"] > 100 and box["height"] > 20, sel
            assert box["x"] >= 0 and box["x"] + box["width"] <= 1280 + 1, sel  # not cut off
            region = screen[int(box["y"]):int(box["y"] + box["height"]),
                            int(box["x"]):int(box["x"] + box["width"])]
            assert region.std() > 10, f"{sel} is blank on screen"
            boxes[sel] = box
        assert boxes["#warnings"]["y"] < boxes["#count-table"]["y"] < boxes["#plot"]["y"]
        assert boxes["#warnings"]["y"] < 300  # in the first screen, not below the fold
        assert "cost more than" in page.locator("#warnings").inner_text()
        assert boxes["#warnings"]["y"] < boxes["#advice"]["y"] < boxes["#count-table"]["y"]
        assert "are not in the source" in page.locator("#advice").inner_text()
        assert "limb-angle error" in page.locator("#count-table").inner_text()
        for img in page.locator("img").all():
            assert img.evaluate("i => i.complete && i.naturalWidth > 0")
        duration = page.evaluate("document.getElementById('movie').duration")
        frames = len(read_remap_stage(out / "remap.usda").target_frames)
        assert duration == pytest.approx(frames / 24, abs=0.2)
        assert page.locator("#jumps").inner_text().isdigit()
        assert page.locator("#settings tr").count() > 10
        browser.close()
    assert all(u.startswith(("file:", "data:")) for u in requests)


# --- comparing two remaps -----------------------------------------------------------------

def test_compare_two_remaps_of_one_target(shot, cli):  # noqa: F811
    d, _ = shot
    source = _poses(40, 0)
    target = source.take(np.r_[5:15, 30:38])
    target = SkeletonSequence(target.topology, np.arange(1001, 1019), target.positions, target.confidence,
                              target.visible, target.fps, target.image_size)  # the shot's target
    b = match(source, target, MatchSettings(refine=False, jump_penalty=0.0, direction_weight=0.5))
    write_remap_stage(b, d / "src.usda", d / "tgt.usda", d / "b.usda")
    code, out, err = cli("report", d / "remap.usda", d / "b.usda", "-o", d / "cmp.html", "--png", d / "cmp.png")
    assert code == 0, err
    text = (d / "cmp.html").read_text()
    ra, rb = read_remap_stage(d / "remap.usda"), read_remap_stage(d / "b.usda")
    assert f'<span id="differ">{int((ra.source_frames != rb.source_frames).sum())}</span>' in text
    differs = re.findall(r'<tr class="differs"><td>([a-z_]+)</td>', text)
    assert sorted(differs) == sorted(k for k in ra.settings if ra.settings[k] != rb.settings.get(k))
    assert {"jump_penalty", "direction_weight"} <= set(differs)
    assert len(_images(text, "plot")) == 1 and cv2.imread(str(d / "cmp.png")) is not None
    # another target: refused in one line naming the file
    other = source.take(np.r_[0:12]).renumbered(1001)
    write_skeleton_stage(other, d / "tgt2.usda")
    c = match(source, other, MatchSettings(refine=False))
    write_remap_stage(c, d / "src.usda", d / "tgt2.usda", d / "c.usda")
    code, _, err = cli("report", d / "remap.usda", d / "c.usda", "-o", d / "bad.html")
    assert code == 3 and "different targets" in err and "c.usda" in err and len(err.strip().splitlines()) == 1
    assert not (d / "bad.html").exists()
    for extra in (["--movie", d / "m.webm"], ["--exr", d / "x.####.exr"]):
        code, _, err = cli("report", d / "remap.usda", d / "b.usda", "-o", d / "bad.html", *extra)
        assert code == 2 and "for the report of one remap" in err
    code, _, err = cli("report", d / "remap.usda", d / "b.usda", d / "c.usda", "-o", d / "bad.html")
    assert code == 2 and "one remap, or two" in err


def test_review_warns_of_loops_with_their_target_ranges():
    """The same few source frames played again and again (the dribbling shot: frames 0-3 five
    times over) is a warning naming the target frames; playing on, holding or one cut back is
    not."""
    source = _poses(90, 0)
    picks = np.r_[40:60, np.tile(np.arange(4), 5), 60:80]  # 20 on, 20 looping over 0-3, 20 on
    r = review_remap(np.arange(1001, 1061), picks, np.ones(60), source, {})
    (loop,) = r.loops  # the loop is target frames 1021-1040, source frames 1-4 (positions 0-3)
    assert 1021 <= loop.first <= 1023 and 1038 <= loop.last <= 1040 and (loop.low, loop.high) == (1, 4)
    assert loop.backs >= 3
    assert any(f"target frames {loop.first}-{loop.last} play source frames 1-4 again and again" in w
               for w in r.warnings), r.warnings
    calm = np.r_[np.repeat(np.arange(10, 30), 2), 5:25]  # every frame twice, then one cut back
    assert review_remap(np.arange(1001, 1061), calm, np.ones(60), source, {}).loops == []


def test_a_render_of_another_remap_is_refused(shot, cli, tmp_path):  # noqa: F811
    """Frames whose headers name no target frame of this remap (another shot's render) are
    refused in one line; frames of this remap showing other picks are warned of (above)."""
    import OpenEXR
    d, _ = shot
    assert cli("render", d / "remap.usda", "-o", d / "exr" / "s.####.exr", "--start", "101")[0] == 0
    (d / "other").mkdir()
    for src in sorted((d / "exr").glob("s.*.exr")):
        f = OpenEXR.File(str(src))
        header = dict(f.header())
        header["usdsprite:targetFrame"] = 900000 + int(header["usdsprite:targetFrame"])
        OpenEXR.File(header, f.channels()).write(str(d / "other" / src.name))
    code, _, err = cli("report", d / "remap.usda", "-o", tmp_path / "r.html", "--exr",
                       d / "other" / "s.####.exr")
    assert code == 3 and "shows no target frame of this remap" in err, err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "r.html").exists()


# --- why a remap glitches, and what would help ---------------------------------------------

def _figure(angles):
    """A HUMAN15 figure per frame from its limbs' on-screen angles (radians, ``(F, 14)``),
    every limb 10 px long, the head at (100, 100)."""
    from usdsprite.core.skeleton import HUMAN15
    n = len(angles)
    pos = np.zeros((n, 15, 2))
    pos[:, 0] = 100
    for k, (a, b) in enumerate(HUMAN15.limbs.tolist()):  # parents come first
        pos[:, b] = pos[:, a] + 10 * np.stack([np.cos(angles[:, k]), np.sin(angles[:, k])], axis=1)
    return SkeletonSequence(HUMAN15, np.arange(1001, 1001 + n), pos, np.ones((n, 15)),
                            np.ones((n, 15), bool), 24, (200, 200))


def _swinging(n, phase=0.0):
    """Every limb swinging 30 degrees either side of its rest direction."""
    rest = np.linspace(0, 2 * np.pi, 14, endpoint=False)
    t = np.arange(n)[:, None] / 5.0 + phase
    return rest + np.radians(30) * np.sin(t + np.arange(14))


def test_advice_says_why_and_what_would_help():
    from usdsprite.match.review import advise, pick_degrees
    src = _figure(_swinging(120))
    # the target: the source's own poses (frames 10-89), except target frames 1031-1040 with
    # both arms pointing against every direction they ever take in the source
    angles = _swinging(120)[10:90].copy()
    angles[30:40, 2:4] += np.pi
    angles[30:40, 5:7] += np.pi
    tgt = _figure(angles)
    picks = np.arange(10, 90)
    picks[60:66] = picks[60]  # a hold where the right frames were there: a pin helps at 1061-1066
    frames = tgt.frames
    review = review_remap(frames, picks, np.ones(80), src, {})
    degrees = pick_degrees(src, picks, tgt, frames)
    assert degrees[:30].max() < 1e-9 and degrees[30:40].min() > 30  # 4 of 14 limbs ~180 off
    lines = advise(review, frames, picks, src, tgt)
    missing = [x for x in lines if "are not in the source" in x]
    assert len(missing) == 1 and "frames 1031-1040" in missing[0], lines
    for limb in ("r_shoulder-r_elbow", "l_elbow-l_wrist"):
        assert limb in missing[0] or limb.replace("r_", "l_") in missing[0]
    pins = [x for x in lines if x.startswith("help: --pin ")]
    assert pins and all(1062 <= int(x.split()[2].split("=")[0]) <= 1066 for x in pins), lines
    t, s = pins[0].split()[2].split("=")
    assert int(s) == src.frames[10 + int(t) - 1001]  # the frame filmed for that target frame
    assert not any("short" in x for x in lines)
    # nothing wrong: no advice
    clean = _figure(_swinging(120)[10:90])
    assert advise(review_remap(frames, np.arange(10, 90), np.ones(80), src, {}), frames,
                  np.arange(10, 90), src, clean) == []


def test_advice_says_when_the_source_is_short():
    from usdsprite.match.review import advise
    src = _figure(_swinging(40))
    tgt = _figure(_swinging(97, 0.3))
    picks = np.r_[0:20, np.tile(np.arange(4), 10), 3:40]  # the dribbling shot: 0-3 over and over
    review = review_remap(tgt.frames, picks, np.ones(97), src, {})
    lines = advise(review, tgt.frames, picks, src, tgt)
    assert any(x.startswith("why: the source is short for this target (40 source frames for 97 "
                            "target frames)") and "more takes" in x for x in lines), lines


def test_the_png_sheet_fills_its_rows_and_wraps_its_text():
    from usdsprite.report.plots import BG
    from usdsprite.report.sheet import Sheet
    sheet = Sheet(600)
    sheet.title("shot010")
    sheet.lines(["word " * 80], bullet="- ")  # wraps to several lines, none past the page
    tiles = [np.full((100, 150, 3), 200, np.uint8) for _ in range(5)]
    sheet.rows(tiles, 3)
    img = sheet.render()
    assert img.shape[1] == 600
    words = np.concatenate(sheet.parts[:2])
    assert words.shape[0] > 44 + 3 * 21  # several lines
    written = np.flatnonzero((words != BG).any(axis=2).any(axis=0))
    assert written.max() < 600 - 8  # the text keeps inside the page
    full = sheet.parts[-2]  # the row of three fills the width (to the rounding)
    lit = np.flatnonzero((full == 200).all(axis=2).any(axis=0))
    assert lit.max() >= 600 - 2 and lit.min() == 0
    short = sheet.parts[-1]  # the last row of two keeps the size of the row above
    assert abs((short == 200).all(axis=2).any(axis=1).sum() - (full == 200).all(axis=2).any(axis=1).sum()) <= 1


def test_report_shows_the_sprite_where_the_target_is(shot, cli, tmp_path):  # noqa: F811
    """--place target (or frames rendered so): every tile and movie frame is the chosen frame
    moved by the remap's placement, its skeleton with it; as filmed otherwise."""
    from dataclasses import replace

    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.report import _Remap
    d, _ = shot
    source, _ = read_skeleton_stage(d / "src.usda")
    target = source.take(np.r_[5:15, 30:38])  # the target 12 px right and 5 down of the source
    target = replace(target, frames=np.arange(1001, 1019), positions=target.positions + [12, 5])
    write_skeleton_stage(target, d / "moved.usda")
    write_remap_stage(match(source, target, MatchSettings(refine=False)), d / "src.usda", d / "moved.usda",
                      d / "remap.usda", target_image_size=(64, 48))
    remap = read_remap_stage(d / "remap.usda")
    assert np.median(remap.placement[:, 0, 2]) > 5 and np.median(remap.placement[:, 1, 2]) > 2
    rep = _Remap(d / "remap.usda")
    filmed = rep.frame_image(3)
    pos = rep.source.positions[rep.picks[3]]
    rep.placed("target")
    m = np.asarray(remap.placement[3], dtype=np.float64)
    w, h = remap.target_image_size
    moved = cv2.warpAffine(filmed, m[:2], (w, h), borderMode=cv2.BORDER_CONSTANT, borderValue=(30, 30, 30))
    np.testing.assert_array_equal(rep.frame_image(3), moved)
    np.testing.assert_allclose(rep._moved(3, pos), pos @ m[:2, :2].T + m[:2, 2])
    # the page follows how the --exr frames were rendered, and --place overrides it
    assert cli("render", d / "remap.usda", "-o", d / "placed" / "s.####.exr", "--place", "target")[0] == 0
    for extra, shown in (([], "placed where the target is"), (["--place", "source"], "where it was filmed")):
        code, _, err = cli("report", d / "remap.usda", "-o", tmp_path / "r.html", "--exr",
                           d / "placed" / "s.####.exr", *extra)
        assert code == 0, err
        assert shown in (tmp_path / "r.html").read_text().split('id="place">')[1].split("</p>")[0]
    # the strip shows a placed frame inside its display window (the target's image)
    strip = _images((tmp_path / "r.html").read_text(), "exr-strip")
    assert strip[0].shape[1] == round(240 * w / h)
