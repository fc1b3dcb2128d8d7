"""The batch's tasks: one function per step, each a plain call a farm manager can run too.

Each step writes its outputs atomically and leaves a stamp beside them (a hash of its
parameters and of its inputs' sizes and times); run again, a step whose outputs exist
with the same stamp does nothing, so a rerun redoes only what is missing or stale.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from usdsprite.batch.manifest import Shot
from usdsprite.formats.files import temporary_beside
from usdsprite.formats.footage import is_sequence_pattern, pattern_glob


def _fingerprint(paths) -> list:
    out = []
    for p in paths:
        p = Path(p)
        files = sorted(p.parent.glob(pattern_glob(p))) if is_sequence_pattern(str(p)) else [p]
        for f in files:
            st = f.stat()
            out.append([str(f), st.st_size, st.st_mtime_ns])
    return out


def _stamp_path(output: Path) -> Path:
    return output.parent / f".{output.name}.usdsprite-stamp"


def _key(step: str, params: dict, inputs) -> str:
    doc = json.dumps({"step": step, "params": params, "inputs": _fingerprint(inputs)},
                     sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()


def _fresh(output: Path, key: str) -> bool:
    stamp = _stamp_path(output)
    return output.exists() and stamp.exists() and stamp.read_text().strip() == key


def _stamp(output: Path, key: str) -> None:
    tmp = temporary_beside(_stamp_path(output))
    tmp.write_text(key)
    os.replace(tmp, _stamp_path(output))


def source_task(shot: Shot) -> str:
    """The source skeleton stage: given, or tracked from the footage."""
    if "stage" in shot.source:
        return shot.source["stage"]
    import dataclasses

    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.track import track_footage, write_mattes
    out = shot.output / "source.usda"
    src = shot.source
    inputs = [src["footage"], src["init"]] + [k for _, k in src.get("keys", [])]
    key = _key("track", src, inputs)
    if _fresh(out, key):
        return str(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    keys = [(int(f), str(Path(src["init"]).parent / p)) for f, p in src.get("keys", [])]
    from usdsprite.track import TrackSettings
    settings = TrackSettings(model=src.get("model", TrackSettings().model))
    result = track_footage(src["footage"], src["init"], keys, src.get("occluded", ()), settings,
                           first_frame=src.get("first_frame", 0), fps=src.get("fps"),
                           color_space=src.get("colorspace"))
    footage = dataclasses.replace(result.footage, path=os.path.relpath(src["footage"], out.parent))
    if src.get("matte"):
        pattern = write_mattes(src["footage"], result.sequence, shot.output / "matte",
                               src.get("first_frame", 0), src.get("fps"))
        footage = dataclasses.replace(footage, matte_path=os.path.relpath(pattern, out.parent))
    write_skeleton_stage(result.sequence, out, footage=footage, provenance={"command": f"batch {shot.name}"})
    _stamp(out, key)
    return str(out)


def target_task(shot: Shot) -> str:
    """The target skeleton stage: given, or imported."""
    t = shot.target
    if "stage" in t:
        return t["stage"]
    from usdsprite.core.projection import VIEWS, OrbitCamera
    from usdsprite.core.rigs import load_joint_map
    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.importers import import_bvh, import_coco, import_openpose, import_usdskel
    out = shot.output / "target.usda"
    kind = next(k for k in ("bvh", "keypoints", "usdskel") if k in t)
    key = _key("import", t, [t[kind]] + ([t["joint_map"]] if "joint_map" in t else []))
    if _fresh(out, key):
        return str(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    az, el = VIEWS.get(t.get("view"), (0.0, 0.0))
    camera = OrbitCamera(t.get("azimuth", az), t.get("elevation", el), t.get("projection", "orthographic"),
                         tuple(t.get("image_size", (1920, 1080))))
    jmap = load_joint_map(t["joint_map"]) if "joint_map" in t else None
    if kind == "bvh":
        seq = import_bvh(t["bvh"], camera, fps=t.get("fps"), joint_map=jmap,
                         first_frame=t.get("first_frame", 0))
    elif kind == "usdskel":
        seq = import_usdskel(t["usdskel"], camera=t.get("camera") or camera,
                             image_size=t.get("image_size"), joint_map=jmap, fps=t.get("fps"))
    elif t.get("format", "openpose") == "openpose":
        seq = import_openpose(t["keypoints"], fps=t.get("fps", 30.0), image_size=t.get("image_size"),
                              person=t.get("person"))
    else:
        seq = import_coco(t["keypoints"], fps=t.get("fps", 30.0), image_size=t.get("image_size"),
                          person=t.get("person"), video=t.get("video"))
    write_skeleton_stage(seq, out, provenance={"command": f"batch {shot.name}"})
    _stamp(out, key)
    return str(out)


def match_task(shot: Shot, source: str, target: str) -> str:
    """The remap stage and its JSON."""
    from usdsprite.formats.remap import write_remap_json, write_remap_stage
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.match import MatchSettings, match
    out = shot.output / "remap.usda"
    key = _key("match", shot.match, [source, target])
    if _fresh(out, key) and (shot.output / "remap.json").exists():
        return str(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    src, _ = read_skeleton_stage(source)
    tgt, _ = read_skeleton_stage(target)
    settings = MatchSettings.from_dict({k: (list(v) if isinstance(v, tuple) else v) for k, v in shot.match.items()})
    result = match(src, tgt, settings)
    write_remap_stage(result, source, target, out, command=f"batch {shot.name}")
    write_remap_json(result, shot.output / "remap.json")
    _stamp(out, key)
    return str(out)


def render_settings(shot: Shot):
    from usdsprite.render import RenderSettings
    return RenderSettings(**{k: v for k, v in shot.render.items() if k != "chunk"})


def chunks(shot: Shot, remap: str) -> list[tuple[int, int]]:
    """Output frame ranges of ``render.chunk`` frames (default 50)."""
    from usdsprite.formats.remap import read_remap_stage
    n = len(read_remap_stage(remap).target_frames)
    start, size = render_settings(shot).start, int(shot.render.get("chunk", 50))
    return [(a, min(a + size, start + n) - 1) for a in range(start, start + n, size)]


def render_task(shot: Shot, remap: str, first: int, last: int) -> str:
    """One chunk of the EXR sequence (render itself skips frames already complete)."""
    from usdsprite.render import render
    pattern = str(shot.output / "exr" / "sprite.####.exr")
    render(remap, pattern, render_settings(shot), range(first, last + 1))
    return pattern


def report_task(shot: Shot, remap: str, *_rendered) -> str:
    from usdsprite.report import build_report
    out = shot.output / "report.html"
    key = _key("report", {}, [remap])
    if not _fresh(out, key):
        build_report(remap, out)
        _stamp(out, key)
    return str(out)
