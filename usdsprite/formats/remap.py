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
from pxr import Gf, Sdf, Usd, Vt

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


def _asset(path: Path, start: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), Path(start).resolve())
    return rel if rel.startswith("..") else f"./{rel}"


def write_remap_stage(result, source_path, target_path, out_path, command: str = "") -> Path:
    """Write ``result`` (a :class:`~usdsprite.match.RemapResult`) as ``out_path``, atomically."""
    out_path = Path(out_path)
    if out_path.suffix.lower() not in fmt.WRITABLE_SUFFIXES:
        raise OutputError(f"output must end in {', '.join(fmt.WRITABLE_SUFFIXES)}", path=out_path)
    with atomic_output(out_path) as tmp:
        # Authored in place beside the output, so the relative reference resolves.
        tmp.unlink()
        stage = Usd.Stage.CreateNew(str(tmp))
        _author_remap(stage, result, source_path, target_path, out_path.parent, command)
        fmt.save_layer(stage.GetRootLayer().Save, out_path)
    return out_path


def _author_remap(stage, result, source_path, target_path, here, command):
    src_asset = _asset(source_path, here)
    settings_json = json.dumps(result.settings.as_dict(), sort_keys=True)
    root = stage.DefinePrim(f"/{fmt.ROOT_NAME}", "SkelRoot")
    root.GetReferences().AddReference(src_asset, f"/{fmt.ROOT_NAME}")
    root.ApplyAPI(fmt.REMAP_API)
    uni = Sdf.VariabilityUniform
    types = Sdf.ValueTypeNames
    root.CreateAttribute(ATTRS["source"], types.Asset, variability=uni).Set(Sdf.AssetPath(src_asset))
    root.CreateAttribute(ATTRS["target"], types.Asset, variability=uni).Set(
        Sdf.AssetPath(_asset(target_path, here)))
    root.CreateAttribute(ATTRS["target_frames"], types.IntArray, variability=uni).Set(
        Vt.IntArray(result.target_frames.tolist()))
    root.CreateAttribute(ATTRS["source_frames"], types.IntArray, variability=uni).Set(
        Vt.IntArray(result.source_frames.tolist()))
    root.CreateAttribute(ATTRS["cost"], types.FloatArray, variability=uni).Set(
        Vt.FloatArray.FromNumpy(np.asarray(result.cost, dtype=np.float32)))
    root.CreateAttribute(ATTRS["segments"], types.Int2Array, variability=uni).Set(
        Vt.Vec2iArray([Gf.Vec2i(int(a), int(b)) for a, b in result.segments]))
    root.CreateAttribute(ATTRS["settings"], types.String, variability=uni).Set(settings_json)
    root.SetCustomDataByKey("usdsprite:settings", settings_json)
    root.SetCustomDataByKey("usdsprite:stats", json.dumps(
        {k: v for k, v in result.stats.items() if k != "passes"}, sort_keys=True))

    anim_path = f"/{fmt.ROOT_NAME}/{fmt.SKEL_NAME}/{fmt.ANIM_NAME}"
    _bake_animation(stage, anim_path, source_path, result.target_frames, result.source_frames)
    stage.SetDefaultPrim(root)
    fmt.set_stage_metadata(stage, result.fps, float(result.target_frames[0]),
                           float(result.target_frames[-1]), {"command": command})


def _bake_animation(stage, anim_path: str, source_path, target_frames, source_frames) -> None:
    """Time samples at every target frame ``t``: the source animation's values at ``r[t]``."""
    src_layer = Sdf.Layer.FindOrOpen(str(Path(source_path).resolve()))
    src = src_layer.GetPrimAtPath(anim_path) if src_layer else None
    if src is None:
        raise InputError(f"the source has no animation at <{anim_path}>", path=source_path)
    anim = stage.OverridePrim(anim_path)
    layer = stage.GetRootLayer()
    targets = [float(t) for t in np.asarray(target_frames).tolist()]
    picks = [float(r) for r in np.asarray(source_frames).tolist()]
    for name, spec in sorted(src.attributes.items()):
        times = src_layer.ListTimeSamplesForPath(spec.path)
        if not times:
            continue  # constant: the reference brings it as it is
        known = set(times)
        missing = sorted({r for r in picks if r not in known})
        if missing:
            raise InputError(f"{name} has no sample at source frame {int(missing[0])}",
                             path=source_path, where=f"<{anim_path}>")
        attr = anim.CreateAttribute(name, spec.typeName, custom=spec.custom,
                                    variability=spec.variability)
        # straight into the layer, in one change block, each source sample read once (a
        # stage-level Set per sample is far slower on long targets)
        values = {r: src_layer.QueryTimeSample(spec.path, r) for r in set(picks)}
        with Sdf.ChangeBlock():
            for t, r in zip(targets, picks):
                layer.SetTimeSample(attr.GetPath(), t, values[r])


def write_remap_json(result, out_path) -> Path:
    """Write the JSON remap atomically: one key a line, each value on its line (json's
    indented form would go through its slower pure-Python encoder)."""
    out_path = Path(out_path)
    lines = (f" {json.dumps(k)}: {json.dumps(v)}" for k, v in result.as_json().items())
    with atomic_output(out_path) as tmp:
        tmp.write_text("{\n" + ",\n".join(lines) + "\n}\n", encoding="utf-8")
    return out_path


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
    return RemapFile(path, Path(src.resolvedPath or layer_dir / src.path),
                     Path(tgt.resolvedPath or layer_dir / tgt.path) if tgt and tgt.path else None,
                     target_frames, source_frames, cost,
                     np.array(get("segments"), dtype=np.int64).reshape(-1, 2), settings,
                     stage.GetTimeCodesPerSecond(), stats if isinstance(stats, dict) else {})


def review_of(remap: RemapFile):
    """The remap's source skeleton and footage, its picks as positions in that skeleton, and
    the :class:`~usdsprite.match.review.Review` (what ``match`` warned of), for ``report`` and
    ``inspect``."""
    from usdsprite.match.review import review_remap
    source, footage = fmt.read_skeleton_stage(remap.source)
    index = {int(f): i for i, f in enumerate(source.frames)}
    missing = [int(s) for s in remap.source_frames if int(s) not in index]
    if missing:
        raise InputError(f"the remap picks source frame {missing[0]}, which the source skeleton "
                         "does not have: match again", path=remap.path)
    picks = np.array([index[int(s)] for s in remap.source_frames], dtype=np.int64)
    review = review_remap(remap.target_frames, picks, remap.cost, source, remap.settings,
                          remap.stats.get("fallback_frames", ()))
    return source, footage, picks, review


def source_footage(remap: RemapFile):
    """The footage the remap's source skeleton was tracked from (``SpriteFootageAPI``)."""
    footage = fmt.read_skeleton_stage(remap.source)[1]
    if footage is None:
        raise InputError("the source stage records no footage (SpriteFootageAPI): track the source "
                         "from footage first", path=remap.source)
    return footage
