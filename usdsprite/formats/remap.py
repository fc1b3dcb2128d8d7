"""The frame remap as USD (schema + value clips) and as JSON.

``REMAP.usda``: the default prim ``</Sprite>`` is a SkelRoot that references
the source skeleton stage, applies ``SpriteRemapAPI`` (source frame per target
frame, cost per frame, movement segments, settings) and retimes the source
animation with value clips, so any USD client plays the source skeleton in
the target's timing. Clip times interpolate linearly, so every step is a held
pair ``(t, r[t]), (t + 1, r[t])``: exact at whole and half frames; at a jump
the later of two entries at one time wins (FIELD-NOTES). Clip times are in
the source's own time codes; they are not rescaled between frame rates.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, Vt

from usdsprite.errors import InputError, OutputError
from usdsprite.formats import usdskel as fmt
from usdsprite.formats.files import atomic_output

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


def _asset(path: Path, start: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), Path(start).resolve())
    return rel if rel.startswith("..") else f"./{rel}"


def clip_times(target_frames, source_frames) -> list[tuple[float, float]]:
    """Held pairs ``(t, r), (t + 1, r)`` for every target frame."""
    out = []
    for t, r in zip(np.asarray(target_frames).tolist(), np.asarray(source_frames).tolist()):
        out.append((float(t), float(r)))
        out.append((float(t) + 1.0, float(r)))
    return out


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
        if not stage.GetRootLayer().Save():
            raise OutputError("USD could not write the layer", path=out_path)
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

    anim = stage.OverridePrim(f"/{fmt.ROOT_NAME}/{fmt.SKEL_NAME}/{fmt.ANIM_NAME}")
    clips = Usd.ClipsAPI(anim)
    clips.SetClipAssetPaths(Sdf.AssetPathArray([Sdf.AssetPath(src_asset)]))
    clips.SetClipPrimPath(f"/{fmt.ROOT_NAME}/{fmt.SKEL_NAME}/{fmt.ANIM_NAME}")
    clips.SetClipActive(Vt.Vec2dArray([Gf.Vec2d(float(result.target_frames[0]), 0.0)]))
    clips.SetClipTimes(Vt.Vec2dArray([Gf.Vec2d(t, r) for t, r in clip_times(
        result.target_frames, result.source_frames)]))
    stage.SetDefaultPrim(root)
    fmt.set_stage_metadata(stage, result.fps, float(result.target_frames[0]),
                           float(result.target_frames[-1]), {"command": command})


def write_remap_json(result, out_path) -> Path:
    """Write the JSON remap atomically."""
    out_path = Path(out_path)
    with atomic_output(out_path) as tmp:
        tmp.write_text(json.dumps(result.as_json(), indent=1) + "\n", encoding="utf-8")
    return out_path


def read_remap_stage(path) -> RemapFile:
    """Read a remap stage back (for rendering and reports)."""
    path = Path(path)
    stage = fmt.open_stage(path)
    root = stage.GetDefaultPrim()
    where = f"<{root.GetPath()}>" if root else None
    if not root or not root.HasAPI(fmt.REMAP_API):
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
    return RemapFile(path, Path(src.resolvedPath or layer_dir / src.path),
                     Path(tgt.resolvedPath or layer_dir / tgt.path) if tgt and tgt.path else None,
                     target_frames, source_frames, cost,
                     np.array(get("segments"), dtype=np.int64).reshape(-1, 2), settings,
                     stage.GetTimeCodesPerSecond())
