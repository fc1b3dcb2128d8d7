"""``usdsprite demo``: the whole pipeline that exists today, on the samples shipped in ``samples/``.

Imports the CMU motion capture in ``samples/mocap`` as a source (jumps and a
turn, seen from the front) and a target (a walk from another subject, seen
three-quarter), validates both stages, and exports the target as OpenPose
keypoints and imports them back.
"""

from __future__ import annotations

from pathlib import Path

from usdsprite.core.projection import VIEWS, OrbitCamera
from usdsprite.errors import CheckFailed, InputError
from usdsprite.formats.openpose import write_folder
from usdsprite.formats.usdcheck import check_file
from usdsprite.formats.usdskel import write_skeleton_stage
from usdsprite.importers import import_bvh, import_openpose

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
    target = import_bvh(mocap / "131_01.bvh", OrbitCamera(*VIEWS["three-quarter"], image_size=size),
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
    say(f"source skeleton   {outputs['source']}  ({source.n_frames} frames, checked)")
    say(f"target skeleton   {outputs['target']}  ({target.n_frames} frames, checked)")
    say(f"target keypoints  {keypoints}/  (OpenPose BODY_25)")
    say(f"round trip        {outputs['target_from_keypoints']}")
    return outputs
