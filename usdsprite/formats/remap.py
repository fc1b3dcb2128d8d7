"""The frame remap as USD (schema + the retimed animation baked at whole frames) and as JSON.

``REMAP.usda``: the default prim ``</Sprite>`` is a SkelRoot that references the source
skeleton stage (its skeleton, footage and schema data), applies ``SpriteRemapAPI`` (source
frame per target frame, cost per frame, movement segments, settings), and overrides the
source animation ``</Sprite/Skel/Anim>`` with time samples at every whole target frame: at
frame ``t``, every animated attribute (translations, ``sprite:confidence``, ...) holds the
source's value at ``r[t]``, copied as it is.

Why samples and not value clips: clips retime without copying, but a held remap needs pairs
``(t, r), (t + 1, r)``, and USD then reports samples just before every frame
(``1001.9999999955592``). usd-core resolves whole frames right through them, but Blender
(5.0) rounds those samples onto frames and plays 74 of the demo's 221 frames a frame late,
and usdsprite's own readers refuse the sub-frame times. Samples at whole frames are what
every client plays alike. Between whole frames USD interpolates linearly between two
neighbouring picks (what a renderer's motion blur samples); the remap itself is defined on
whole frames. The source is referenced, not copied, so the stage stays small and says what
it came from; the copied samples are a few kB a frame.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdSkel, Vt

import usdsprite.formats.usd_schema  # noqa: F401  (the schema, known before any stage opens)
from usdsprite.errors import InputError, OutputError
from usdsprite.formats import usdskel as fmt
from usdsprite.io.atomic import atomic_output

ATTRS = {
    "source": "sprite:remap:source",
    "target": "sprite:remap:target",
    "target_frames": "sprite:remap:targetFrames",
    "source_frames": "sprite:remap:sourceFrames",
    "cost": "sprite:remap:cost",
    "segments": "sprite:remap:segments",
    "settings": "sprite:remap:settings",
    "takes": "sprite:remap:takes",
    "take_prims": "sprite:remap:takePrims",
    "take_names": "sprite:remap:takeNames",
    "source_takes": "sprite:remap:sourceTakes",
    "segment_takes": "sprite:remap:segmentTakes",
    "placement": "sprite:remap:placement",
    "target_image_size": "sprite:remap:targetImageSize",
}


@dataclass(frozen=True)
class RemapFile:
    """A remap read back from a stage or JSON file."""

    path: Path
    source: Path
    target: Path | None
    target_frames: np.ndarray
    source_frames: np.ndarray
    cost: np.ndarray
    segments: np.ndarray
    settings: dict
    fps: float
    stats: dict  #: what ``match`` counted (``fallback_frames``, ``jumps`` ...); {} if not recorded
    takes: tuple = ()  #: the :class:`~usdsprite.formats.library.TakeRef` of every take, in order
    source_takes: np.ndarray | None = None  #: the take of each chosen source frame
    segment_takes: np.ndarray | None = None  #: the take of each segment
    placement: np.ndarray | None = None  #: ``(T, 3, 3)`` source-to-target pixels; None if not recorded
    target_image_size: tuple | None = None  #: the target's image (width, height), if recorded

    def take_of(self, k: int) -> str:
        """The name of the take target frame position ``k`` shows."""
        return self.takes[int(self.source_takes[k])].name


def _asset(path: Path, start: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), Path(start).resolve())
    return rel if rel.startswith("..") else f"./{rel}"


def write_remap_stage(result, takes, target_path, out_path, command: str = "",
                      target_image_size=None) -> Path:
    """Write ``result`` (a :class:`~usdsprite.match.RemapResult`) as ``out_path``, atomically.
    ``takes``: the :class:`~usdsprite.formats.library.TakeRef` of each of the result's takes,
    or the one source stage's path."""
    from usdsprite.formats.library import TakeRef
    out_path = Path(out_path)
    if out_path.suffix.lower() not in fmt.WRITABLE_SUFFIXES:
        raise OutputError(f"output must end in {', '.join(fmt.WRITABLE_SUFFIXES)}", path=out_path)
    if isinstance(takes, (str, os.PathLike)):
        takes = [TakeRef(result.take_names[0], Path(takes))]
    with atomic_output(out_path) as tmp:
        # Authored in place beside the output, so the relative reference resolves.
        tmp.unlink()
        stage = Usd.Stage.CreateNew(str(tmp))
        _author_remap(stage, result, list(takes), target_path, out_path.parent, command,
                      target_image_size)
        fmt.save_layer(stage.GetRootLayer().Save, out_path)
    return out_path


def _author_remap(stage, result, takes, target_path, here, command, target_image_size=None):
    src_asset = _asset(takes[0].stage, here)
    settings_json = json.dumps(result.settings.as_dict(), sort_keys=True)
    root = stage.DefinePrim(f"/{fmt.ROOT_NAME}", "SkelRoot")
    if takes[0].prim:
        root.GetReferences().AddReference(src_asset, Sdf.Path(takes[0].prim))
    else:
        root.GetReferences().AddReference(src_asset)
    root.ApplyAPI(fmt.REMAP_API)
    uni = Sdf.VariabilityUniform
    types = Sdf.ValueTypeNames

    def put(key, kind, value):
        root.CreateAttribute(ATTRS[key], kind, variability=uni).Set(value)

    put("source", types.Asset, Sdf.AssetPath(src_asset))
    put("target", types.Asset, Sdf.AssetPath(_asset(target_path, here)))
    put("target_frames", types.IntArray, Vt.IntArray(result.target_frames.tolist()))
    put("source_frames", types.IntArray, Vt.IntArray(result.source_frames.tolist()))
    put("cost", types.FloatArray, Vt.FloatArray.FromNumpy(np.asarray(result.cost, dtype=np.float32)))
    put("segments", types.Int2Array, Vt.Vec2iArray([Gf.Vec2i(int(a), int(b)) for a, b in result.segments]))
    put("settings", types.String, settings_json)
    put("takes", types.AssetArray, Sdf.AssetPathArray([_asset(t.stage, here) for t in takes]))
    put("take_prims", types.StringArray, Vt.StringArray([t.prim for t in takes]))
    put("take_names", types.StringArray, Vt.StringArray([t.name for t in takes]))
    put("source_takes", types.IntArray, Vt.IntArray(result.source_takes.tolist()))
    put("segment_takes", types.IntArray, Vt.IntArray(result.segment_takes.tolist()))
    if result.placement is not None:
        # Gf matrices are row-vector: the transpose of the column-vector matrix recorded
        put("placement", types.Matrix3dArray, Vt.Matrix3dArray.FromNumpy(
            np.ascontiguousarray(np.transpose(result.placement, (0, 2, 1)))))
    if target_image_size is not None:
        put("target_image_size", types.Int2, Gf.Vec2i(*map(int, target_image_size)))
    root.SetCustomDataByKey("usdsprite:settings", settings_json)
    root.SetCustomDataByKey("usdsprite:stats", json.dumps(
        {k: v for k, v in result.stats.items() if k != "passes"}, sort_keys=True))

    anim_path = f"/{fmt.ROOT_NAME}/{fmt.SKEL_NAME}/{fmt.ANIM_NAME}"
    _bake_animation(stage, anim_path, takes, result.target_frames, result.source_frames,
                    result.source_takes)
    stage.SetDefaultPrim(root)
    fmt.set_stage_metadata(stage, result.fps, float(result.target_frames[0]),
                           float(result.target_frames[-1]), {"command": command})


def _anim_spec(take, hold: list):
    """(layer, prim spec) holding the take's animation samples: the take's own layer, also
    when a library references it (the stage that opened it put in ``hold``, to keep it)."""
    if not take.prim:
        layer = Sdf.Layer.FindOrOpen(str(Path(take.stage).resolve()))
        path = f"/{fmt.ROOT_NAME}/{fmt.SKEL_NAME}/{fmt.ANIM_NAME}"
        spec = layer.GetPrimAtPath(path) if layer else None
        if spec is not None:
            return layer, spec
    stage = fmt.open_stage(take.stage)
    hold.append(stage)
    root = stage.GetPrimAtPath(take.prim) if take.prim else fmt.find_skel_root(stage, take.stage)
    query = UsdSkel.Cache().GetSkelQuery(fmt.find_skeleton(root, take.stage))
    anim = query.GetAnimQuery().GetPrim() if query and query.GetAnimQuery() else None
    for spec in (anim.GetPrimStack() if anim else []):
        attr = spec.attributes.get("translations")
        if attr is not None and spec.layer.ListTimeSamplesForPath(attr.path):
            return spec.layer, spec
    raise InputError(f"take {take.name!r} has no animation samples", path=take.stage)


def _bake_animation(stage, anim_path: str, takes, target_frames, source_frames, source_takes) -> None:
    """Time samples at every target frame ``t``: the values of its take's animation at ``r[t]``."""
    anim = stage.OverridePrim(anim_path)
    layer = stage.GetRootLayer()
    targets = np.asarray(target_frames).tolist()
    picks = np.asarray(source_frames).tolist()
    which = np.asarray(source_takes).tolist()
    made, hold = {}, []
    for k, take in enumerate(takes):
        mine = [i for i, w in enumerate(which) if w == k]
        if not mine:
            continue
        src_layer, src = _anim_spec(take, hold)
        where = f"<{src.path}>"
        for name, spec in sorted(src.attributes.items()):
            times = src_layer.ListTimeSamplesForPath(spec.path)
            if not times:
                continue  # constant: the reference brings it as it is
            known = set(times)
            missing = sorted({picks[i] for i in mine if float(picks[i]) not in known})
            if missing:
                raise InputError(f"{name} of take {take.name!r} has no sample at source frame "
                                 f"{int(missing[0])}", path=take.stage, where=where)
            attr = made.get(name)
            if attr is None:
                attr = made[name] = anim.CreateAttribute(name, spec.typeName, custom=spec.custom,
                                                         variability=spec.variability)
            # straight into the layer, in one change block, each source sample read once (a
            # stage-level Set per sample is far slower on long targets)
            values = {r: src_layer.QueryTimeSample(spec.path, float(r)) for r in {picks[i] for i in mine}}
            with Sdf.ChangeBlock():
                for i in mine:
                    layer.SetTimeSample(attr.GetPath(), float(targets[i]), values[picks[i]])


def write_remap_json(result, out_path) -> Path:
    """Write the JSON remap atomically: one key a line, each value on its line (json's
    indented form would go through its slower pure-Python encoder)."""
    out_path = Path(out_path)
    lines = (f" {json.dumps(k)}: {json.dumps(v)}" for k, v in result.as_json().items())
    with atomic_output(out_path) as tmp:
        tmp.write_text("{\n" + ",\n".join(lines) + "\n}\n", encoding="utf-8")
    return out_path


def write_remap(result, takes, target_path, out_path, command: str = "", target_image_size=None,
                json_path=None) -> None:
    """The remap stage and, with ``json_path``, its JSON: both or neither (the JSON is renamed
    into place only once the stage is). What ``match``, ``batch`` and ``steer`` all write."""
    if not json_path:
        write_remap_stage(result, takes, target_path, out_path, command, target_image_size)
        return
    with atomic_output(json_path) as tmp:
        try:
            write_remap_json(result, tmp)
        except OutputError as exc:
            exc.path = str(json_path)  # the user's name, not the temporary's
            raise
        write_remap_stage(result, takes, target_path, out_path, command, target_image_size)


def read_remap_stage(path) -> RemapFile:
    """Read a remap stage back (for rendering and reports)."""
    path = Path(path)
    stage = fmt.open_stage(path)
    root = stage.GetDefaultPrim()
    where = f"<{root.GetPath()}>" if root else None
    if not root or not root.HasAPI(fmt.REMAP_API):
        if root and root.HasAPI(fmt.SKELETON_API):
            roles = (f"--source {path.name} --target TARGET.usda" if root.HasAPI(fmt.FOOTAGE_API)
                     else f"--source SOURCE.usda --target {path.name}")
            kind = "it records footage: a source" if root.HasAPI(fmt.FOOTAGE_API) else "no footage: a target"
            raise InputError(f"this is a skeleton stage, not a remap: match it first with "
                             f"`usdsprite match {roles} -o remap.usda` ({kind})", path=path, where=where)
        raise InputError("not a remap stage: the default prim lacks SpriteRemapAPI", path=path,
                         where=where)

    def get(key):
        attr = root.GetAttribute(ATTRS[key])
        value = attr.Get() if attr else None
        if value is None:
            raise InputError(f"{ATTRS[key]} is missing", path=path, where=where)
        return value

    layer_dir = path.resolve().parent
    src = get("source")
    tgt = root.GetAttribute(ATTRS["target"]).Get() if root.GetAttribute(ATTRS["target"]) else None
    target_frames = np.array(get("target_frames"), dtype=np.int64)
    source_frames = np.array(get("source_frames"), dtype=np.int64)
    cost = np.array(get("cost"), dtype=np.float32)
    if not (len(target_frames) == len(source_frames) == len(cost)) or not len(target_frames):
        raise InputError(f"remap arrays disagree: {len(target_frames)} target frames, "
                         f"{len(source_frames)} source frames, {len(cost)} costs", path=path, where=where)
    try:
        settings = json.loads(get("settings"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{ATTRS['settings']} is not JSON: {exc}", path=path, where=where) from None
    try:
        stats = json.loads(root.GetCustomDataByKey("usdsprite:stats") or "{}")
    except (TypeError, json.JSONDecodeError):
        stats = {}  # a hand-edited stage: the counts are derived again where needed
    source = Path(src.resolvedPath or layer_dir / src.path)
    segments = np.array(get("segments"), dtype=np.int64).reshape(-1, 2)
    takes, source_takes, segment_takes = _read_takes(root, source, len(source_frames),
                                                     len(segments), path, where, layer_dir)
    place_attr = root.GetAttribute(ATTRS["placement"])
    place = place_attr.Get() if place_attr else None
    placement = None
    if place is not None:
        placement = np.transpose(np.array(place, dtype=np.float64).reshape(-1, 3, 3), (0, 2, 1))
        if len(placement) != len(target_frames):
            raise InputError(f"{ATTRS['placement']} has {len(placement)} matrices for "
                             f"{len(target_frames)} target frames", path=path, where=where)
    size_attr = root.GetAttribute(ATTRS["target_image_size"])
    size = tuple(size_attr.Get()) if size_attr and size_attr.Get() is not None else None
    return RemapFile(path, source,
                     Path(tgt.resolvedPath or layer_dir / tgt.path) if tgt and tgt.path else None,
                     target_frames, source_frames, cost, segments, settings,
                     stage.GetTimeCodesPerSecond(), stats if isinstance(stats, dict) else {},
                     takes, source_takes, segment_takes, placement,
                     size if size and size[0] > 0 else None)


def _read_takes(root, source: Path, n_frames: int, n_segments: int, path, where, layer_dir):
    """(TakeRefs, take of each pick, take of each segment); a remap without takes (written
    before libraries) is one take, its source."""
    from usdsprite.formats.library import TakeRef, take_name

    def value(key):
        attr = root.GetAttribute(ATTRS[key])
        return attr.Get() if attr else None

    assets = value("takes")
    if assets is None:
        return ((TakeRef(take_name(source), source),), np.zeros(n_frames, np.int64),
                np.zeros(n_segments, np.int64))
    prims = list(value("take_prims") or [])
    names = list(value("take_names") or [])
    which = np.array(value("source_takes") or [], dtype=np.int64)
    seg = np.array(value("segment_takes") or [], dtype=np.int64)
    k = len(assets)
    if not k or len(prims) != k or len(names) != k:
        raise InputError(f"remap takes disagree: {k} takes, {len(prims)} prim paths, {len(names)} "
                         "names", path=path, where=where)
    if len(which) != n_frames or len(seg) != n_segments:
        raise InputError(f"{ATTRS['source_takes']} has {len(which)} entries and "
                         f"{ATTRS['segment_takes']} {len(seg)}, for {n_frames} frames and "
                         f"{n_segments} segments", path=path, where=where)
    bad = np.flatnonzero((which < 0) | (which >= k))
    if len(bad) or ((seg < 0) | (seg >= k)).any():
        raise InputError(f"{ATTRS['source_takes']} names take {int(which[bad[0]]) if len(bad) else '?'}"
                         f", and there are {k} takes", path=path, where=where)
    refs = tuple(TakeRef(str(n), Path(a.resolvedPath or layer_dir / a.path), str(p))
                 for a, p, n in zip(assets, prims, names))
    return refs, which, seg


def review_of(remap: RemapFile):
    """The remap's takes, their skeletons as one :class:`~usdsprite.match.takes.Library`, the
    picks as positions in its sequence, and the :class:`~usdsprite.match.review.Review`
    (what ``match`` warned of), for ``report`` and ``inspect``."""
    from usdsprite.match.review import review_remap
    from usdsprite.match.settings import MatchSettings
    from usdsprite.formats.library import read_takes
    from usdsprite.match.takes import gap_for, library
    takes = read_takes(list(remap.takes))
    known = {k: v for k, v in remap.settings.items() if k in ("max_skip", "stutter_window")}
    lib = library([(t.ref.name, t.sequence) for t in takes], gap_for(MatchSettings(**known)))
    index = {(int(k), int(f)): i for i, (k, f) in enumerate(zip(*lib.local(np.arange(lib.sequence.n_frames))))}
    picks = []
    for k, s in zip(remap.source_takes.tolist(), remap.source_frames.tolist()):
        if (k, s) not in index:
            raise InputError(f"the remap picks frame {s} of take {remap.takes[k].name!r}, which its "
                             "skeleton does not have: match again", path=remap.path)
        picks.append(index[(k, s)])
    picks = np.array(picks, dtype=np.int64)
    review = review_remap(remap.target_frames, picks, remap.cost, lib.sequence, remap.settings,
                          remap.stats.get("fallback_frames", ()), lib.name_of)
    return takes, lib, picks, review


def take_footage(remap: RemapFile) -> list:
    """The footage each of the remap's takes was tracked from (``SpriteFootageAPI``)."""
    from usdsprite.formats.library import footage_of
    return footage_of(list(remap.takes))
