"""Run by Blender's Python (PyPI ``bpy``): import a USD stage as Blender does, play every
frame, and write each armature bone's head in world space, per frame, as JSON.

    .venv-blender/bin/python tests/blender/dump_usd.py STAGE.usda OUT.json
"""

import json
import sys

import bpy


def main(path: str, out: str) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.wm.usd_import(filepath=path)
    if "FINISHED" not in result:
        sys.exit(f"Blender could not import {path}: {result}")
    scene = bpy.context.scene
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    names = [b.name for b in arm.data.bones]
    frames = {}
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        frames[str(f)] = [list(arm.matrix_world @ arm.pose.bones[n].head) for n in names]
    doc = {"blender": bpy.app.version_string, "usd": bool(bpy.app.build_options.usd),
           "bones": names, "frame_start": scene.frame_start, "frame_end": scene.frame_end,
           "fps": scene.render.fps / scene.render.fps_base, "frames": frames}
    with open(out, "w") as fh:
        json.dump(doc, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
