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
from usdsprite.io.atomic import temporary_beside
from usdsprite.formats.media import is_sequence_pattern, pattern_glob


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


def _source_step(shot: Shot, take: int = 0) -> tuple[str, str | None]:
    """The stage of the source's ``take`` and the key it is made under (None: the manifest
    gives it). One tracked source is ``source.usda``; several are ``takes/take1.usda`` ...,
    so the takes are named take1, take2 ... in pins and excludes."""
    src = shot.source[take]
    if "stage" in src:
        return src["stage"], None
    inputs = [src["footage"]] + ([src["init"]] if "init" in src else []) + [k for _, k in src.get("keys", [])]
    name = "source.usda" if len(shot.source) == 1 else f"takes/take{take + 1}.usda"
    return str(shot.output / name), _key("track", src, inputs)


def _target_step(shot: Shot) -> tuple[str, str | None]:
    t = shot.target
    if "stage" in t:
        return t["stage"], None
    kind = next(k for k in ("bvh", "keypoints", "usdskel") if k in t)
    return str(shot.output / "target.usda"), _key(
        "import", t, [t[kind]] + ([t["joint_map"]] if "joint_map" in t else []))


def _report_key(remap: str, exr: str | None) -> str:
    return _key("report", {}, [remap] + ([exr] if exr else []))


def finished(shot: Shot) -> list[str] | None:
    """The outputs of a shot a rerun would leave as they are (every step's output there and
    made from the inputs as they are now), or None. Checked in the client, so that a rerun
    of a finished batch starts no cluster."""
    from usdsprite.render import pending
    try:
        steps = [_source_step(shot, k) for k in range(len(shot.source))] + [_target_step(shot)]
        if any(key is not None and not _fresh(Path(out), key) for out, key in steps):
            return None
        remap = shot.output / "remap.usda"
        if not (_fresh(remap, _key("match", shot.match, [out for out, _ in steps]))
                and (shot.output / "remap.json").exists()):
            return None
        pattern = str(shot.output / "exr" / "sprite.####.exr")
        if pending(str(remap), pattern, render_settings(shot)):
            return None
        outputs = [str(remap), pattern]
        if shot.report:
            report = shot.output / "report.html"
            if not _fresh(report, _report_key(str(remap), pattern)):
                return None
            outputs.append(str(report))
        return outputs
    except Exception:  # noqa: BLE001 - anything amiss: the cluster runs the shot and says what
        return None


def source_task(shot: Shot, take: int = 0) -> str:
    """The skeleton stage of the source's ``take``: given, or tracked from the footage."""
    path, key = _source_step(shot, take)
    if key is None or _fresh(Path(path), key):
        return path
    from usdsprite.track import track_footage
    src = shot.source[take]
    result = track_footage(src["footage"], src.get("init"), _keys(src), src.get("occluded", ()),
                           _track_settings(src), first_frame=src.get("first_frame", 0),
                           fps=src.get("fps"), color_space=src.get("colorspace"))
    return _write_source(shot, take, result.sequence, result.footage, key)


def _keys(src: dict) -> list:
    return [(int(f), str(p)) for f, p in src.get("keys", [])]  # the manifest made them absolute


def _track_settings(src: dict):
    from usdsprite.track import TrackSettings
    return TrackSettings(**{k: src[k] for k in ("model", "mirror", "detail") if k in src})


def _write_source(shot: Shot, take: int, seq, footage, key: str) -> str:
    """The tracked ``seq`` as the take's source stage, its footage (and matte) recorded."""
    import dataclasses

    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.track import write_mattes
    path, _ = _source_step(shot, take)
    out = Path(path)
    src = shot.source[take]
    out.parent.mkdir(parents=True, exist_ok=True)
    footage = dataclasses.replace(footage, path=os.path.relpath(src["footage"], out.parent))
    if src.get("matte"):
        pattern = write_mattes(src["footage"], seq, shot.output / "matte",
                               src.get("first_frame", 0), src.get("fps"))
        footage = dataclasses.replace(footage, matte_path=os.path.relpath(pattern, out.parent))
    write_skeleton_stage(seq, out, footage=footage,
                         provenance={"command": f"batch {shot.name}",
                                     "track": _track_settings(src).as_dict()})
    _stamp(out, key)
    return str(out)


def track_spans(shot: Shot, take: int = 0) -> list[tuple[int, int]] | None:
    """The chunks the farm tracks the source's ``take`` in (:mod:`usdsprite.track.chunks`):
    ``track_chunk`` frames each (sharing ``track_overlap``), or None for one task (a given
    stage, footage no longer than one chunk, or the flow alone, which only clicks start)."""
    from usdsprite.formats.media import open_footage
    from usdsprite.track import TrackSettings
    from usdsprite.track.chunks import CHUNK_FRAMES, OVERLAP, spans
    src = shot.source[take]
    if "stage" in src or src.get("model", TrackSettings().model) == "none":
        return None
    foot = open_footage(src["footage"], src.get("first_frame", 0), src.get("fps"))
    parts = spans(foot.frames[0], foot.frames[-1], int(src.get("track_chunk", CHUNK_FRAMES)),
                  int(src.get("track_overlap", OVERLAP)))
    return parts if len(parts) > 1 else None


def track_chunk_task(shot: Shot, take: int, first: int, last: int) -> str:
    """Frames ``first``..``last`` of the take's footage tracked as a chunk of their own: a
    skeleton stage under ``tracking/``, stamped like every step (a rerun redoes only the
    chunks that are missing or stale)."""
    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.track import track_footage
    _, source_key = _source_step(shot, take)
    out = shot.output / "tracking" / f"take{take + 1}" / f"chunk.{first}-{last}.usda"
    key = _key("track chunk", {"source": source_key, "span": [first, last]}, [])
    if _fresh(out, key):
        return str(out)
    src = shot.source[take]
    result = track_footage(src["footage"], src.get("init"), _keys(src), src.get("occluded", ()),
                           _track_settings(src), first_frame=src.get("first_frame", 0),
                           fps=src.get("fps"), color_space=src.get("colorspace"), span=(first, last),
                           threads=_worker_threads())
    out.parent.mkdir(parents=True, exist_ok=True)
    write_skeleton_stage(result.sequence, out, provenance={"command": f"batch {shot.name}",
                                                           "span": f"{first}-{last}"})
    _stamp(out, key)
    return str(out)


def _worker_threads() -> int:
    """The threads of the Dask worker this runs on (its chunk's model uses as many), or 2."""
    try:
        from distributed import get_worker
        return max(1, int(get_worker().state.nthreads))
    except (ImportError, ValueError, AttributeError):
        return 2


def stitch_task(shot: Shot, take: int, *chunks: str) -> str:
    """The take's source stage from its tracked ``chunks``, stitched in their overlaps."""
    path, key = _source_step(shot, take)
    if _fresh(Path(path), key):
        return path
    from usdsprite.core.footage import Footage
    from usdsprite.formats.media import open_footage
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.track import footage_colour_space
    from usdsprite.track.chunks import stitch
    src = shot.source[take]
    seq = stitch([read_skeleton_stage(c)[0] for c in chunks])
    foot = open_footage(src["footage"], src.get("first_frame", 0), src.get("fps"))
    footage = Footage(src["footage"], foot.frame_range, foot.size, foot.fps,
                      color_space=footage_colour_space(foot, src.get("colorspace")),
                      decoded=tuple(foot.decoded or ()))
    return _write_source(shot, take, seq, footage, key)


def target_task(shot: Shot) -> str:
    """The target skeleton stage: given, or imported."""
    path, key = _target_step(shot)
    if key is None:
        return path
    from usdsprite.core.projection import VIEWS, OrbitCamera
    from usdsprite.core.rigs import load_joint_map
    from usdsprite.formats.usdskel import write_skeleton_stage
    from usdsprite.importers import import_bvh, import_coco, import_openpose, import_usdskel
    t = shot.target
    out = Path(path)
    kind = next(k for k in ("bvh", "keypoints", "usdskel") if k in t)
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


def match_task(shot: Shot, target: str, *sources: str) -> str:
    """The remap stage and its JSON, against every take of the source; a steered shot's
    records the command that remakes it (:func:`usdsprite.steer.steering.command`)."""
    from usdsprite.formats.library import takes_of
    from usdsprite.formats.remap import write_remap
    from usdsprite.formats.usdskel import read_skeleton_stage
    from usdsprite.match import MatchSettings
    from usdsprite.match.takes import match_takes
    from usdsprite.steer import steering
    out = shot.output / "remap.usda"
    key = _key("match", shot.match, [*sources, target])
    if _fresh(out, key) and (shot.output / "remap.json").exists():
        return str(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    takes = takes_of(sources)
    tgt, _ = read_skeleton_stage(target)
    settings = MatchSettings.from_dict({k: (list(v) if isinstance(v, tuple) else v) for k, v in shot.match.items()})
    result, _ = match_takes([(t.ref.name, t.sequence) for t in takes], tgt, settings)
    json_path = shot.output / "remap.json"
    command = (steering.command(sources, target, out, shot.steering, json_path) if shot.steering
               else f"batch {shot.name}")
    write_remap(result, [t.ref for t in takes], target, out, command, tgt.image_size, json_path)
    _stamp(out, key)
    return str(out)


def render_settings(shot: Shot):
    from usdsprite.render import RenderSettings
    return RenderSettings(**{k: v for k, v in shot.render.items() if k != "chunk"})


def chunks(shot: Shot, remap: str) -> list[tuple[int, int]]:
    """Output frame ranges of ``render.chunk`` frames (default 50)."""
    from usdsprite.formats.remap import read_remap_stage
    frames = read_remap_stage(remap).target_frames
    n = len(frames)
    start = render_settings(shot).start
    start = int(frames[0]) if start is None else start
    size = int(shot.render.get("chunk", 50))
    return [(a, min(a + size, start + n) - 1) for a in range(start, start + n, size)]


def render_task(shot: Shot, remap: str, first: int, last: int) -> str:
    """One chunk of the EXR sequence (render itself skips frames already complete)."""
    from usdsprite.render import render
    pattern = str(shot.output / "exr" / "sprite.####.exr")
    render(remap, pattern, render_settings(shot), range(first, last + 1))
    return pattern


def report_task(shot: Shot, remap: str, *rendered) -> str:
    """The report, with a strip of the rendered frames (made again when they change)."""
    from usdsprite.report import build_report
    out = shot.output / "report.html"
    exr = rendered[0] if rendered else None
    key = _report_key(remap, exr)
    if not _fresh(out, key):
        build_report(remap, out, exr=exr)
        _stamp(out, key)
    return str(out)
