"""``usdsprite demo``: the whole pipeline that exists today, on the samples shipped in ``samples/``.

Imports the CMU motion capture in ``samples/mocap`` as a source (jumps, a turn
and walking, seen from the front at 30 fps) and a target (another subject's
hop, seen three-quarter at 24 fps from frame 1001), validates both stages,
round-trips the target through OpenPose keypoints, and matches the target to
the source: a remap stage (value clips retime the source skeleton) and its JSON.
"""

from __future__ import annotations

from pathlib import Path

from usdsprite.core.projection import VIEWS, OrbitCamera
from usdsprite.errors import CheckFailed, InputError
from usdsprite.formats.openpose import write_folder
from usdsprite.formats.usdcheck import check_file
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.formats.remap import write_remap_json, write_remap_stage
from usdsprite.importers import import_bvh, import_openpose
from usdsprite.match import match

SAMPLES = Path(__file__).resolve().parent.parent / "samples"


def run_demo(out: Path, say=print) -> dict[str, Path]:
    """Run the demo into ``out``; return the outputs by name."""
    mocap = SAMPLES / "mocap"
    if not (mocap / "01_01.bvh").exists():
        raise InputError("the samples are missing (usdsprite demo runs from a source checkout)",
                         path=mocap)
    out.mkdir(parents=True, exist_ok=True)
    size = (1280, 720)
    source = import_bvh(mocap / "01_01.bvh", OrbitCamera(image_size=size), fps=30,
                        frame_range=(1, 2751))  # frame 0 is an added T-pose
    target = import_bvh(mocap / "131_03.bvh", OrbitCamera(*VIEWS["three-quarter"], image_size=size),
                        fps=24, first_frame=1001)
    outputs = {
        "source": write_skeleton_stage(source, out / "source.usda", provenance={"command": "demo"}),
        "target": write_skeleton_stage(target, out / "target.usda", provenance={"command": "demo"}),
    }
    for name in ("source", "target"):
        problems = check_file(outputs[name])
        if problems:
            raise CheckFailed(problems, path=outputs[name])
    keypoints = out / "target_openpose"
    write_folder(target, keypoints, prefix="target")
    back = import_openpose(keypoints, fps=target.fps, image_size=target.image_size)
    outputs["keypoints"] = keypoints
    outputs["target_from_keypoints"] = write_skeleton_stage(
        back, out / "target_from_keypoints.usda", provenance={"command": "demo"})
    result = match(source, target)
    outputs["remap"] = write_remap_stage(result, outputs["source"], outputs["target"],
                                         out / "remap.usda", command="usdsprite demo")
    outputs["remap_json"] = write_remap_json(result, out / "remap.json")
    problems = check_file(outputs["remap"])
    if problems:
        raise CheckFailed(problems, path=outputs["remap"])
    st = result.stats
    say(f"source skeleton   {outputs['source']}  ({source.n_frames} frames, checked)")
    say(f"target skeleton   {outputs['target']}  ({target.n_frames} frames, checked)")
    say(f"target keypoints  {keypoints}/  (OpenPose BODY_25)")
    say(f"round trip        {outputs['target_from_keypoints']}")
    say(f"remap             {outputs['remap']}  ({st['jumps']} jumps, longest freeze "
        f"{st['longest_freeze']}, {st['stutters']} stutters; checked)")
    say(f"remap as JSON     {outputs['remap_json']}")
    return outputs
