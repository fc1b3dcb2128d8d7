"""Steering speed as a supervisor meets it: re-matches in the server, and frames in the page.

- **Demo re-match**: the demo's remap (``usdsprite demo``, 221 x 240 frames) opened as
  ``usdsprite steer`` opens it, re-matched with a new pin each time (so no result is
  reused), server side: the goal is 1 s.
- **Large re-match**: a 54,000-frame source against a 9,000-frame target (the stages of
  ``match_speed.py``'s large case, from the shared motion capture): the server's re-match
  with a new pin, alternated with the ``usdsprite match`` command on the same stages as a
  fresh process (start-up, reading and writing included), at least 5 pairs; the goal is the
  median of the pairs' ratios <= 1.5. Beside it, the refinement pass alone inside those
  re-matches (the pass that follows a pin's stretch), timed as it runs.
- **Scrubbing**: the demo's page with its rendered EXRs in headless Chromium (Debian's
  package, through Playwright): the right arrow pressed every 150 ms through 80 frames (a
  supervisor stepping), each frame timed from the key press's request to the image drawn;
  the goal is every frame within 100 ms. Then the arrow held (a press every 30 ms, the
  page drops frames it cannot show in time) and a jump to 40 frames away, reported. The
  peer: decoding the same footage frame from its PNG (OpenCV), in this process.

The machine's load average is printed before and after; a run waits for a quiet machine
(``quiet.py``). With ``--markdown`` the page's picture is written to ``docs/steer.png``.

    .venv/bin/python benchmarks/steer_speed.py [--demo DIR] [--repeat 7]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import markdown
import quiet
import match_speed
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def _timed_refinement():
    """Wrap the matcher's refinement pass so that each run's time is kept."""
    from usdsprite.match import matcher
    runs, inner = [], matcher._refine

    def timed(*a, **kw):
        t = time.perf_counter()
        try:
            return inner(*a, **kw)
        finally:
            runs.append(time.perf_counter() - t)
    matcher._refine = timed
    return runs


def _pins(session, k: int) -> dict:
    """A pin of target frame k-th of the way in to a source frame in the middle, new each time."""
    frames = session.remap.target_frames
    t = int(frames[(len(frames) * (k % 8 + 1)) // 9])
    s = int(session.frame_of[(len(session.frame_of) // 2 + 37 * k) % len(session.frame_of)])
    return {"pins": [[t, s]]}


def demo_rematch(args, page, demo: Path) -> None:
    from usdsprite.steer.session import Session
    app = Session(demo / "remap.usda")
    app.rematch(_pins(app, 99))  # the kernels loaded, as the server's warm thread does first
    secs = []
    for k in range(args.repeat):
        t = time.perf_counter()
        app.rematch(_pins(app, k))
        secs.append(time.perf_counter() - t)
    med = statistics.median(secs)
    print(f"demo re-match ({len(app.remap.target_frames)} x {len(app.frame_of)}), server side: "
          f"median {med * 1000:.1f} ms (runs {', '.join(f'{s * 1000:.1f}' for s in secs)})", flush=True)
    page.goal("demo: a re-match, server side, s", f"{med:.3f}", "<= 1", med <= 1)


def large_rematch(args, page, folder: Path) -> None:
    from usdsprite.steer.session import Session
    src, tgt = match_speed.write_stages("large", folder)
    first = match_speed.run_cli("large", src, tgt, folder)  # the remap the page opens
    app = Session(folder / "large-remap.usda")
    refinements = _timed_refinement()
    app.rematch(_pins(app, 99))
    cli, server = [first], []
    refinements.clear()
    for k in range(max(args.repeat, 5)):
        t = time.perf_counter()
        app.rematch(_pins(app, k))
        server.append(time.perf_counter() - t)
        cli.append(match_speed.run_cli("large-cli", src, tgt, folder))
    cli_s = [r["seconds"] for r in cli[1:]]
    pairs = [s / c for s, c in zip(server, cli_s)]
    ratio = statistics.median(pairs)
    refine = statistics.median(refinements)
    print(f"large (54,000 x 9,000): the match command median {statistics.median(cli_s):.2f} s "
          f"(runs {', '.join(f'{s:.2f}' for s in cli_s)}); the server's re-match median "
          f"{statistics.median(server):.2f} s (runs {', '.join(f'{s:.2f}' for s in server)}); "
          f"the pairs' ratios {', '.join(f'{r:.2f}' for r in pairs)}: median {ratio:.3f}", flush=True)
    print(f"large: the refinement pass alone inside those re-matches, median {refine:.2f} s "
          f"({refine / statistics.median(server):.2f} of a re-match)", flush=True)
    page.goal("54,000 x 9,000: a re-match / the match command", f"{ratio:.3f}", "<= 1.5", ratio <= 1.5)
    page.goal("54,000 x 9,000: the refinement pass alone, s", f"{refine:.2f}",
              f"below a re-match ({statistics.median(server):.2f} s)", refine < statistics.median(server))


def scrubbing(args, page, demo: Path) -> None:
    import cv2
    from playwright.sync_api import sync_playwright

    from usdsprite.steer.server import close, serve
    from usdsprite.steer.session import Session
    app = Session(demo / "remap.usda", exr=str(demo / "exr" / "sprite.####.exr"))
    srv = serve(app, 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{srv.server_address[1]}/?token={srv.token}"
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                        args=["--no-sandbox", "--disable-gpu"])
            tab = browser.new_page(viewport={"width": 1300, "height": 1000})
            tab.goto(url)
            tab.wait_for_selector("body[data-ready='1']")
            tab.wait_for_timeout(1500)  # the frames ahead of the first start to be encoded

            def run(presses: int, pause_ms: int) -> list[float]:
                tab.evaluate("window.steer.frameTimes = []")
                for _ in range(presses):
                    tab.keyboard.press("ArrowRight")
                    tab.wait_for_timeout(pause_ms)
                tab.wait_for_timeout(400)
                return tab.evaluate("window.steer.frameTimes")

            stepping = run(80, 150)
            held = run(60, 30)
            tab.evaluate("window.steer.frameTimes = []")
            n = len(app.remap.target_frames)
            tab.fill("#scrub", str(min(int(tab.evaluate("window.steer.i")) + 40, n - 1)))
            tab.dispatch_event("#scrub", "input")
            tab.wait_for_timeout(1500)
            jump = tab.evaluate("window.steer.frameTimes")
            if args.markdown:
                tab.fill("#scrub", "40")
                tab.dispatch_event("#scrub", "input")
                tab.wait_for_timeout(800)
                tab.screenshot(path=str(ROOT / "docs" / "steer.png"), full_page=True)
            browser.close()
    finally:
        srv.shutdown()
        close(srv)
    # the peer: the footage frame decoded from its PNG
    files = sorted((demo / "footage").glob("*.png"))[:40]
    peer = []
    for f in files:
        t = time.perf_counter()
        cv2.imread(str(f))
        peer.append(time.perf_counter() - t)
    peer_ms = 1000 * statistics.median(peer)
    med, p95, worst = (statistics.median(stepping), float(np.percentile(stepping, 95)), max(stepping))
    print(f"scrubbing, a press every 150 ms: {len(stepping)} frames shown, median {med:.1f} ms, "
          f"95th percentile {p95:.1f} ms, slowest {worst:.1f} ms (decoding the footage frame's PNG "
          f"alone: {peer_ms:.1f} ms, {med / peer_ms:.2f}x)", flush=True)
    print(f"scrubbing, the key held (a press every 30 ms): {len(held)} of 60 frames shown, median "
          f"{statistics.median(held):.1f} ms, slowest {max(held):.1f} ms", flush=True)
    print(f"a jump of 40 frames: {', '.join(f'{t:.1f}' for t in jump)} ms; the frame cache held "
          f"{app.cache.size / 2**20:.1f} MiB ({len(app.cache.items)} frames) of its "
          f"{app.cache.limit / 2**20:.0f} MiB cap", flush=True)
    page.goal("scrubbing the demo a frame a press: the slowest frame, ms", f"{worst:.1f}", "<= 100",
              worst <= 100)
    page.goal("scrubbing: the median frame / decoding its PNG", f"{med / peer_ms:.2f}", "", None)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--demo", type=Path, help="the output folder of `usdsprite demo` (default: made "
                                             "in a temporary folder)")
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--cases", default="demo,large,scrub")
    quiet.add_arguments(p)
    markdown.add_argument(p, "steer_speed")
    args = p.parse_args()
    if not match_speed.MOCAP.exists():
        sys.exit(f"needs the shared motion capture at {match_speed.MOCAP}")
    cases = set(args.cases.split(","))
    with markdown.recording(args.markdown, "Steering speed", __doc__) as page, \
            tempfile.TemporaryDirectory(prefix="steer-speed-") as tmp:
        folder = Path(tmp)
        demo = args.demo
        if demo is None and cases & {"demo", "scrub"}:
            demo = folder / "demo"
            subprocess.run([str(Path(sys.executable).parent / "usdsprite"), "-q", "demo", "-o", str(demo)],
                           check=True)
        print(f"machine: {markdown.cpu_model()}, {os.cpu_count()} cores, Python "
              f"{platform.python_version()}; " + quiet.before(args), flush=True)
        if "demo" in cases:
            demo_rematch(args, page, demo)
        if "large" in cases:
            large_rematch(args, page, folder)
        if "scrub" in cases:
            scrubbing(args, page, demo)
        print(quiet.after())


if __name__ == "__main__":
    main()
