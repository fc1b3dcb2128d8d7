"""``usdsprite demo``: the whole pipeline, on the motion capture shipped in ``mocap/`` beside this file.

1. footage: :func:`usdsprite.demo.source_footage.make` renders a textured figure performing CMU 01_01
   (jumps, a turn, walking) as a 1280x720 PNG sequence, with its first-frame joints;
2. track: the joints are tracked through it into a source skeleton stage (footage recorded);
3. import: another subject's hop (CMU 131_03), seen from the front at 24 fps, from frame
   1001, is the target; it is also round-tripped through OpenPose keypoints;
4. match: a remap stage (the source skeleton retimed, baked at whole frames) and its JSON;
5. render: the EXR sequence, header-stamped, frames 1001 on;
6. report: the HTML page (warnings, plots, tiles at jumps and cost peaks, the rendered frames), its PNG and a preview movie.

Every stage is checked with ``usdsprite check``'s validators.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from usdsprite.core.projection import OrbitCamera
from usdsprite.demo.source_footage import make as make_footage
from usdsprite.errors import CheckFailed
from usdsprite.formats.openpose import write_folder
from usdsprite.formats.remap import write_remap_json, write_remap_stage
from usdsprite.formats.usdcheck import check_file
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.importers import import_bvh, import_openpose
from usdsprite.match import MatchSettings
from usdsprite.match.takes import match_takes
from usdsprite.render import RenderSettings, render
from usdsprite.report import build_report
from usdsprite.track import track_footage, write_mattes

#: The CMU motion capture the demo is made from (with its acknowledgement, ``README.md``).
MOCAP = Path(__file__).resolve().parent / "mocap"


def _checked(path: Path) -> Path:
    problems = check_file(path)
    if problems:
        raise CheckFailed(problems, path=path)
    return path


def run_demo(out: Path, say=print) -> dict[str, Path]:
    """Run the demo into ``out``; return the outputs by name."""
    out.mkdir(parents=True, exist_ok=True)
    pattern, init = make_footage(out)
    provenance = {"command": "usdsprite demo"}

    tracked = track_footage(pattern, init)
    footage = tracked.footage
    rel = Path(pattern).relative_to(out)
    mattes = write_mattes(pattern, tracked.sequence, out / "matte")
    source_path = out / "source.usda"
    write_skeleton_stage(tracked.sequence, source_path,
                         footage=replace(footage, path=str(rel),
                                         matte_path=str(Path(mattes).relative_to(out))),
                         provenance=provenance)
    target = import_bvh(MOCAP / "131_03.bvh", OrbitCamera(image_size=(1280, 720)), fps=24,
                        first_frame=1001)
    target_path = write_skeleton_stage(target, out / "target.usda", provenance=provenance)
    keypoints = out / "target_openpose"
    write_folder(target, keypoints, prefix="target")
    back = import_openpose(keypoints, fps=target.fps, image_size=target.image_size)
    round_trip = write_skeleton_stage(back, out / "target_from_keypoints.usda", provenance=provenance)

    # the target has the rig's feet and hands, the tracked source the body: matched on the body
    result, _ = match_takes([("source", tracked.sequence)], target, MatchSettings())
    remap = write_remap_stage(result, source_path, target_path, out / "remap.usda",
                              command="usdsprite demo", target_image_size=target.image_size)
    remap_json = write_remap_json(result, out / "remap.json")
    for path in (source_path, target_path, round_trip, remap):
        _checked(path)
    exrs = out / "exr" / "sprite.####.exr"
    done = render(remap, str(exrs), RenderSettings(start=1001, compression="zip"))
    placed = out / "exr_placed" / "sprite.####.exr"
    render(remap, str(placed), RenderSettings(start=1001, compression="zip", place="target"))
    report = build_report(remap, out / "report.html", png=out / "report.png", movie=out / "preview.webm",
                          exr=str(exrs))
    st = result.stats
    say(f"footage           {pattern}  ({tracked.sequence.n_frames} frames, made from CMU 01_01)")
    say(f"source skeleton   {source_path}  (tracked, {len(tracked.flagged)} joint-frames flagged; checked)")
    say(f"target skeleton   {target_path}  ({target.n_frames} frames from CMU 131_03; checked)")
    say(f"target keypoints  {keypoints}/  (OpenPose BODY_25, read back into {round_trip})")
    say(f"remap             {remap}  ({st['jumps']} jumps, longest freeze {st['longest_freeze']}, "
        f"{st['stutters']} stutters; checked) and {remap_json}")
    say(f"EXR sequence      {exrs}  ({done['written'] + done['skipped']} frames from 1001, as filmed)")
    say(f"placed sequence   {placed}  (the same frames where the target is: render --place target)")
    say(f"report            {report['html']}  (and {report['png']}, preview movie {report['movie']})")
    return {"report": report["html"], "report_png": report["png"], "movie": report["movie"],
            "footage": Path(pattern), "source": source_path, "target": target_path,
            "keypoints": keypoints, "target_from_keypoints": round_trip, "remap": remap,
            "remap_json": remap_json, "exr": exrs, "exr_placed": placed}
