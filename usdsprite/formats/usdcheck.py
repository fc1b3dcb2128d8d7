"""``usdsprite check`` and ``inspect``: USD's validators plus usdsprite's own checks.

USD's validators (``UsdValidation``, the ones usd-core ships) catch a missing
SkelBindingAPI, a Skeleton outside a SkelRoot and missing stage metadata.
They do not catch what makes UsdSkel silently fall back to the rest pose or
print a warning only at read time: array sizes that disagree with the
joints (OpenUSD issue 2829), a SkelAnimation without all of translations,
rotations and scales, NaN positions, or usdsprite's schema data missing.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Usd, UsdSkel, UsdValidation

import usdsprite.formats.usd_schema  # noqa: F401  (the schema, known before any stage opens)
from usdsprite.core.skeleton import Topology, check_detail, level_of
from usdsprite.errors import UsdSpriteError
from usdsprite.formats import usdskel as fmt

_ARRAYS = ("translations", "rotations", "scales", fmt.ATTR_CONFIDENCE, fmt.ATTR_VISIBILITY)


def usd_validation_problems(stage: Usd.Stage) -> list[str]:
    """Every error and warning USD's own validators report, one line each."""
    registry = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    out = []
    for err in ctx.Validate(stage):
        if err.HasNoError():
            continue
        sites = [f"<{s.GetPrim().GetPath()}>" for s in err.GetSites() if s.IsPrim()]
        where = f" {sites[0]}" if sites else ""
        out.append(f"{err.GetName()}{where}: {err.GetMessage()}")
    return out


def _anim_problems(anim: UsdSkel.Animation, n_joints: int) -> list[str]:
    where = f"<{anim.GetPath()}>"
    problems = []
    for name in ("translations", "rotations", "scales"):
        attr = anim.GetPrim().GetAttribute(name)
        if not attr or not attr.HasAuthoredValue():
            problems.append(f"{where}.{name} is not authored: UsdSkel reads the rest pose for "
                            "every frame")
    joints = anim.GetJointsAttr().Get() or []
    if len(joints) != n_joints:
        problems.append(f"{where}.joints has {len(joints)} entries, the Skeleton {n_joints}")
    for name in _ARRAYS:
        attr = anim.GetPrim().GetAttribute(name)
        if not attr or not attr.HasAuthoredValue():
            continue
        times = attr.GetTimeSamples() or [Usd.TimeCode.Default()]
        for t in times:
            value = attr.Get(t)
            if value is None:
                continue
            frame = "default" if isinstance(t, Usd.TimeCode) else f"frame {t:g}"
            if len(value) != len(joints):
                problems.append(f"{where}.{name} has {len(value)} entries at {frame}, "
                                f"joints {len(joints)}")
                break
            arr = np.array(value, dtype=np.float64)
            if not np.isfinite(arr).all():
                problems.append(f"{where}.{name} holds NaN or infinite values at {frame}")
                break
            if name == fmt.ATTR_CONFIDENCE and ((arr < 0) | (arr > 1)).any():
                problems.append(f"{where}.{name} lies outside [0, 1] at {frame}")
                break
        if name == "translations":
            bad = [t for t in attr.GetTimeSamples() if abs(t - round(t)) > 1e-6]
            if bad:
                problems.append(f"{where}.translations has time samples off whole frames "
                                f"(first {bad[0]:g})")
    return problems


def sprite_problems(stage: Usd.Stage) -> list[str]:
    """usdsprite's own checks of a skeleton stage."""
    problems = []
    if stage.GetTimeCodesPerSecond() != stage.GetFramesPerSecond():
        problems.append(f"timeCodesPerSecond {stage.GetTimeCodesPerSecond():g} differs from "
                        f"framesPerSecond {stage.GetFramesPerSecond():g}: DCCs will retime")
    default = stage.GetDefaultPrim()
    if not default:
        problems.append("no defaultPrim: referencing this file needs an explicit prim path")
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    if not roots:
        problems.append("no SkelRoot: DCC importers will not find a character")
    for root in roots:
        rwhere = f"<{root.GetPath()}>"
        if root.HasAPI(fmt.SKELETON_API):
            size = root.GetAttribute(fmt.ATTR_IMAGE_SIZE).Get()
            if size is None or min(size) <= 0:
                problems.append(f"{rwhere}.{fmt.ATTR_IMAGE_SIZE} is missing or not positive")
        elif not root.HasAPI(fmt.REMAP_API):
            problems.append(f"{rwhere} lacks {fmt.SKELETON_API} (not written by usdsprite?)")
        if root.HasAPI(fmt.FOOTAGE_API):
            for key, attr_name in fmt.FOOTAGE_ATTRS.items():
                attr = root.GetAttribute(attr_name)
                if key != "matte_path" and (not attr or attr.Get() in (None, "")):
                    problems.append(f"{rwhere}.{attr_name} is missing")
            try:
                fmt.read_footage(root)
            except UsdSpriteError as exc:
                problems.append(f"{rwhere}: {exc}")
        for prim in Usd.PrimRange(root):
            if not prim.IsA(UsdSkel.Skeleton):
                continue
            skel = UsdSkel.Skeleton(prim)
            where = f"<{prim.GetPath()}>"
            joints = skel.GetJointsAttr().Get() or []
            try:
                topo = Topology(tuple(joints))
                check_detail(topo)
                wrong = fmt.level_mismatch(root, topo)
                if wrong:
                    problems.append(f"{rwhere}.{wrong}")
            except UsdSpriteError as exc:
                problems.append(f"{where}.joints: {exc}")
            for name in ("bindTransforms", "restTransforms"):
                value = prim.GetAttribute(name).Get()
                if value is not None and len(value) != len(joints):
                    problems.append(f"{where}.{name} has {len(value)} entries, joints {len(joints)}")
                if name == "bindTransforms" and value is not None:
                    dets = [np.linalg.det(np.array(m)) for m in value]
                    if any(d <= 0 for d in dets):
                        problems.append(f"{where}.bindTransforms has a matrix with determinant "
                                        "<= 0 (Blender drops the animation)")
            if not prim.HasAPI(UsdSkel.BindingAPI):
                problems.append(f"{where} lacks SkelBindingAPI: skel:animationSource is ignored "
                                "and every frame reads as the rest pose")
                continue
            targets = UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()
            if not targets:
                problems.append(f"{where} has no skel:animationSource")
                continue
            anim_prim = stage.GetPrimAtPath(targets[0])
            if not anim_prim or not anim_prim.IsA(UsdSkel.Animation):
                problems.append(f"{where}.skel:animationSource points at <{targets[0]}>, which "
                                "is not a SkelAnimation")
                continue
            problems += _anim_problems(UsdSkel.Animation(anim_prim), len(joints))
    return problems


def remap_problems(stage: Usd.Stage, path) -> list[str]:
    """A remap stage's own data, as a hand edit can leave it: the arrays, the source it names,
    and the retimed animation against the remap attribute (what render and a DCC each read)."""
    from usdsprite.formats.remap import ATTRS
    root = stage.GetDefaultPrim()
    where = f"<{root.GetPath()}>"
    values = {}
    for key in ("target_frames", "source_frames", "cost"):
        attr = root.GetAttribute(ATTRS[key])
        value = attr.Get() if attr else None
        if value is None:
            return [f"{where}.{ATTRS[key]} is missing"]
        values[key] = np.array(value, dtype=np.float64)
    tf, sf, cost = values["target_frames"], values["source_frames"], values["cost"]
    problems = []
    if not len(tf) == len(sf) == len(cost):
        return [f"{where}: remap arrays disagree: {len(tf)} target frames, {len(sf)} source "
                f"frames, {len(cost)} costs"]
    if not len(tf):
        return [f"{where}: the remap is empty"]
    if (np.diff(tf) <= 0).any():
        problems.append(f"{where}.{ATTRS['target_frames']} is not increasing")
    bad = np.flatnonzero(~np.isfinite(cost) | (cost < 0))
    if len(bad):
        problems.append(f"{where}.{ATTRS['cost']}: {len(bad)} costs are NaN, infinite or negative "
                        f"(first at target frame {int(tf[bad[0]])})")
    src_attr = root.GetAttribute(ATTRS["source"])
    asset = src_attr.Get() if src_attr else None
    if not asset or not asset.path:
        return problems + [f"{where}.{ATTRS['source']} is missing"]
    from usdsprite.formats.library import read_takes
    from usdsprite.formats.remap import read_remap_stage
    try:
        remap = read_remap_stage(path)  # the takes' arrays, checked against each other
    except UsdSpriteError as exc:
        return problems + [str(exc)]
    here = Path(path).resolve().parent
    project = here.parent
    takes_attr = root.GetAttribute(ATTRS["takes"])
    recorded = takes_attr.Get() if takes_attr else None
    assets, key = (list(recorded), "takes") if recorded is not None else ([asset], "source")
    named = [("source", asset, remap.source)] + [(key, a, ref.stage) for a, ref in zip(assets, remap.takes)
                                                 if key == "takes"]
    for name, a, file in named:
        if Path(a.path).is_absolute() or not file.resolve().is_relative_to(project):
            problems.append(f"{where}.{ATTRS[name]} {a.path!r} points outside the project "
                            f"({project}): a moved or shared folder will not find it")
    for name, a, file in named:
        if not file.exists():
            return problems + [f"{where}.{ATTRS[name]}: {a.path} does not exist"]
    try:
        takes = read_takes(list(remap.takes))
    except UsdSpriteError as exc:
        return problems + [f"{where}.{ATTRS[key]}: {exc}"]
    index = [{int(f): i for i, f in enumerate(t.sequence.frames)} for t in takes]
    outside = [(int(k), int(f)) for k, f in zip(remap.source_takes, sf)
               if f != int(f) or int(f) not in index[int(k)]]
    if outside:
        k, _ = outside[0]
        seq = takes[k].sequence
        of = f" of take {takes[k].ref.name!r}" if len(takes) > 1 else ""
        problems.append(f"{where}.{ATTRS['source_frames']}: {len(outside)} frames are not in the "
                        f"source{of} ({int(seq.frames[0])}-{int(seq.frames[-1])}), e.g. "
                        f"{', '.join(str(f) for f in sorted({f for w, f in outside if w == k})[:3])}")
        return problems
    # the retimed animation (what a DCC plays) must show the frames the attribute names
    try:
        remapped, _ = fmt.read_skeleton_stage(path)
    except UsdSpriteError as exc:
        return problems + [f"the retimed animation does not read: {exc}"]
    at = {int(f): i for i, f in enumerate(remapped.frames)}
    wrong = [int(t) for t, k, r in zip(tf, remap.source_takes.tolist(), sf) if int(t) not in at
             or not np.allclose(np.nan_to_num(remapped.positions[at[int(t)]]),
                                np.nan_to_num(takes[k].sequence.positions[index[k][int(r)]]), atol=1e-3)]
    if wrong:
        problems.append(f"the retimed animation disagrees with {ATTRS['source_frames']} at "
                        f"{len(wrong)} target frames (first {wrong[0]}): render follows the "
                        "attribute, a DCC the animation; match again")
    return problems


def check_file(path) -> list[str]:
    """All problems in a file: USD's validators, then usdsprite's checks (and a remap's)."""
    stage = fmt.open_stage(path)
    problems = usd_validation_problems(stage) + sprite_problems(stage)
    root = stage.GetDefaultPrim()
    if root and root.HasAPI(fmt.REMAP_API):
        problems += remap_problems(stage, path)
    from usdsprite.formats.library import is_library
    if is_library(stage):
        problems += library_problems(path)
    return problems


def library_problems(path) -> list[str]:
    """A library's takes, as ``match`` reads them: each there and readable, and together one
    library (one skeleton layout, frame rate and image size, each footage once)."""
    from usdsprite.errors import MatchError
    from usdsprite.formats.library import takes_of
    from usdsprite.match.takes import library
    stage = fmt.open_stage(path)
    rate = stage.GetTimeCodesPerSecond()
    for prim in stage.GetDefaultPrim().GetChildren():
        for spec in prim.GetPrimStack()[1:]:  # the referenced takes' own layers
            own = spec.layer.timeCodesPerSecond
            if spec.layer.HasTimeCodesPerSecond() and own != rate:
                return [f"take {prim.GetName()!r} runs at {own:g} fps and the library at {rate:g} fps "
                        f"(USD retimes the take to fit): make the library again"]
    try:
        takes = takes_of([path])
        library([(t.ref.name, t.sequence) for t in takes], 1)
    except (UsdSpriteError, MatchError) as exc:
        return [str(exc)]
    return []


def _joint_frames(seq, mask) -> dict:
    """How many joint-frames ``mask`` holds, and per joint the frame ranges."""
    from usdsprite.core.skeleton import format_ranges, ranges_of
    mask = mask & ~seq.missing
    by_joint = {name: format_ranges(ranges_of(seq.frames[mask[:, j]].tolist()))
                for j, name in enumerate(seq.topology.names) if mask[:, j].any()}
    return {"count": int(mask.sum()), "share": round(float(mask.mean()), 4), "by_joint": by_joint}


def inspect_file(path) -> dict:
    """What a skeleton stage holds: joints, frames, rate, image, footage, visibility."""
    path = Path(path)
    layer = fmt.open_layer(path)  # held: the remap check below reopens the stage, not the file
    library = _library_info(path)
    if library is not None:
        return library
    seq, footage = fmt.read_skeleton_stage(path)
    vis = seq.visible.mean(axis=0)
    info = {
        "file": str(path),
        "origin": seq.origin,
        "level": level_of(seq.topology),
        "joints": list(seq.topology.names),
        "joint_paths": list(seq.topology.paths),
        "frames": {"first": int(seq.frames[0]), "last": int(seq.frames[-1]),
                   "count": seq.n_frames, "gaps": [list(g) for g in seq.frame_gaps()]},
        "fps": seq.fps,
        "image_size": list(seq.image_size),
        "visible_share": {n: round(float(v), 4) for n, v in zip(seq.topology.names, vis)},
        "visible_share_all": round(float(seq.visible.mean()), 4),
        "missing_share_all": round(float(seq.missing.mean()), 4),
        "flagged": _joint_frames(seq, seq.flagged),
        "low_confidence": _joint_frames(seq, (seq.confidence < 0.5) & seq.visible & ~seq.flagged),
        "empty_frames": {"count": int(seq.missing.all(axis=1).sum()),
                         "ranges": [list(r) for r in seq.empty_ranges()],
                         "summary": seq.empty_summary()},
        "footage": None if footage is None else {
            "path": os.path.normpath(footage.path), "frame_range": list(footage.frame_range),
            "resolution": list(footage.resolution), "fps": footage.fps,
            "matte_path": os.path.normpath(footage.matte_path) if footage.matte_path else ""},
        "remap": _remap_info(path),
    }
    del layer
    return info


def _library_info(path: Path) -> dict | None:
    """For a library of takes: each take's frames, rate, image and footage; else None."""
    from usdsprite.formats.library import is_library, takes_of
    if not is_library(fmt.open_stage(path)):
        return None
    takes = takes_of([path])
    return {"file": str(path), "library": [
        {"name": t.ref.name, "frames": [int(t.sequence.frames[0]), int(t.sequence.frames[-1])],
         "count": t.sequence.n_frames, "fps": t.sequence.fps, "image_size": list(t.sequence.image_size),
         "footage": os.path.normpath(t.footage.path) if t.footage else None,
         "matte": os.path.normpath(t.footage.matte_path) if t.footage and t.footage.matte_path else ""}
        for t in takes]}


def _remap_info(path: Path) -> dict | None:
    """For a remap stage: what it picks and the warnings ``match`` printed; else None."""
    stage = fmt.open_stage(path)
    root = stage.GetDefaultPrim()
    if not root or not root.HasAPI(fmt.REMAP_API):
        return None
    from usdsprite.formats.remap import read_remap_stage, review_of
    r = read_remap_stage(path)
    takes, lib, _, review = review_of(r)
    used = np.bincount(r.source_takes, minlength=len(takes))
    from usdsprite.steer.steering import approval_of
    return {"approval": approval_of(path, r), "source": str(r.source), "target": str(r.target) if r.target else None,
            "target_frames": len(r.target_frames), "source_frames_used": review.used,
            "source_frames": lib.sequence.n_frames, **review.counts, "warnings": review.warnings,
            "takes": [{"name": t.ref.name, "stage": os.path.normpath(t.ref.stage), "prim": t.ref.prim,
                       "frames": t.sequence.n_frames, "target_frames": int(n)}
                      for t, n in zip(takes, used)]}


def format_inspection(info: dict) -> str:
    if "library" in info:
        takes = info["library"]
        lines = [f"file        {info['file']}",
                 f"library     {len(takes)} takes, {sum(t['count'] for t in takes)} frames, "
                 f"{takes[0]['fps']:g} fps, {takes[0]['image_size'][0]}x{takes[0]['image_size'][1]} px"]
        lines += [f"  take {t['name']:<9}frames {t['frames'][0]}-{t['frames'][1]} ({t['count']}), "
                  f"footage {t['footage'] or 'none'}" + (f", matte {t['matte']}" if t["matte"] else "")
                  for t in takes]
        return "\n".join(lines)
    fr = info["frames"]
    lines = [
        f"file        {info['file']}",
        f"origin      {info['origin'] or '-'}",
        f"frames      {fr['first']}-{fr['last']} ({fr['count']} frames"
        + (f", gaps {', '.join(f'{a}-{b}' for a, b in fr['gaps'])})" if fr["gaps"] else ")"),
        f"fps         {info['fps']:g}",
        f"image       {info['image_size'][0]}x{info['image_size'][1]} px",
        f"visible     {100 * info['visible_share_all']:.1f}% of joints "
        f"({100 * info['missing_share_all']:.1f}% missing)",
        f"people      {info['empty_frames']['summary']}",
    ]
    for key, label, what in (("flagged", "flagged", "the tracker flagged (lost, or its "
                              "forward-backward check failed; confidence 0.1)"),
                             ("low_confidence", "low conf.", "at confidence below 0.5: the "
                              "tracker or detector was unsure there (the matcher still uses them, "
                              "down to match --min-confidence); where a joint is wrong, add a key "
                              "there (track --key)")):
        part = info[key]
        if part["count"]:
            lines.append(f"{label:<12}{part['count']} joint-frames ({100 * part['share']:.1f}%) {what}")
            for name, ranges in list(part["by_joint"].items())[:15]:
                lines.append(f"  {name:<14}{ranges[:100]}")
    rm = info.get("remap")
    if rm:
        lines.append(f"remap       {rm['target_frames']} target frames from {rm['source_frames_used']} "
                     f"of {rm['source_frames']} source frames ({rm['source']}); {rm['jumps']} jumps, "
                     f"longest freeze {rm['longest_freeze']}, {rm['stutters']} stutters")
        if len(rm["takes"]) > 1:
            for t in rm["takes"]:
                lines.append(f"  take {t['name']:<9}{t['target_frames']} target frames from its "
                             f"{t['frames']} ({t['stage']}{'<' + t['prim'] + '>' if t['prim'] else ''})")
        lines.extend(f"warning     {w}" for w in rm["warnings"])
        ap = rm.get("approval")
        if ap:
            lines.append(f"approved    by {ap['by']} on {ap['at']} (settings sha256 "
                         f"{ap['settings_sha256'][:12]}…)" + ("" if ap["holds"] else
                         ": NO LONGER HOLDS, the remap was matched again since; approve it again"))
        else:
            lines.append("approved    no (usdsprite steer, Approve)")
    ft = info["footage"]
    if ft:
        lines.append(f"footage     {ft['path']} frames {ft['frame_range'][0]}-{ft['frame_range'][1]}, "
                     f"{ft['resolution'][0]}x{ft['resolution'][1]}, {ft['fps']:g} fps"
                     + (f", matte {ft['matte_path']}" if ft["matte_path"] else ""))
    else:
        lines.append("footage     none")
    lines.append(f"joints      {len(info['joints'])}" + (f", level {info['level']}" if info.get("level") else
                                                            ", a rig's own (no level)"))
    for name, share in info["visible_share"].items():
        lines.append(f"  {name:<14}visible {100 * share:5.1f}%")
    return "\n".join(lines)

