"""2D skeleton sequences as UsdSkel stages: the format every usdsprite command shares.

Layout (what Maya, Houdini and Blender importers need):

- ``SkelRoot`` ``</Sprite>`` (default prim) with ``SpriteSkeletonAPI`` and, for
  footage, ``SpriteFootageAPI``;
- ``Skeleton`` ``</Sprite/Skel>`` with ``SkelBindingAPI`` and
  ``skel:animationSource``; its prim transform ``translate(0, H*k, 0) *
  rotateX(180) * scale(k)`` flips image pixels (y down) into the scene (y up)
  with a positive determinant, so bind and rest matrices stay pure translations;
- ``SkelAnimation`` ``</Sprite/Skel/Anim>`` with ``translations`` time-sampled
  on frame numbers, ``rotations`` and ``scales`` authored (a missing one makes
  every frame read back as the rest pose), and the ``sprite:confidence`` /
  ``sprite:visibility`` arrays in joint order.

Positions are quantised to 1/256 px, which makes the round trip exact.
A missing joint is written at its parent's position plus the rest offset
(so a DCC shows a sensible pose), with confidence 0 and not visible; reading
turns that back into NaN.
"""

from __future__ import annotations

import os
import re
import sys
import warnings
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt

import usdsprite.formats.usd_schema  # noqa: F401  (the schema, known before any stage opens)
import usdsprite
from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import SkeletonSequence, Topology, check_detail, level_of
from usdsprite.errors import InputError, OutputError, UsdSpriteError
from usdsprite.io.atomic import atomic_output

ROOT_NAME = "Sprite"
SKEL_NAME = "Skel"
ANIM_NAME = "Anim"

SKELETON_API = "SpriteSkeletonAPI"
FOOTAGE_API = "SpriteFootageAPI"
REMAP_API = "SpriteRemapAPI"

ATTR_IMAGE_SIZE = "sprite:imageSize"
ATTR_PIXEL_SCALE = "sprite:pixelScale"
ATTR_ORIGIN = "sprite:origin"
ATTR_LEVEL = "sprite:level"
ATTR_CONFIDENCE = "sprite:confidence"
ATTR_VISIBILITY = "sprite:visibility"
FOOTAGE_ATTRS = {
    "path": "sprite:footage:path",
    "frame_range": "sprite:footage:frameRange",
    "resolution": "sprite:footage:resolution",
    "fps": "sprite:footage:fps",
    "matte_path": "sprite:footage:mattePath",
    "color_space": "sprite:footage:colorSpace",
    "decoded": "sprite:footage:decodedFrames",
}

#: Image height in scene units; the pixel scale k is this over the height in pixels.
SCENE_HEIGHT = 2.0
QUANTUM = 1.0 / 256.0
WRITABLE_SUFFIXES = (".usda", ".usdc", ".usd")


def _require_schema() -> None:
    if Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(SKELETON_API) is None:
        raise UsdSpriteError(
            f"usdsprite's USD schema is not registered: import usdsprite.formats.usd_schema before any stage is opened in the process, or put "
            f"{usdsprite.SCHEMA_DIR} on PXR_PLUGINPATH_NAME before the DCC starts")


def quantise(positions: np.ndarray) -> np.ndarray:
    """Round pixel positions to the 1/256 px grid stored in USD."""
    return np.round(np.asarray(positions, dtype=np.float64) / QUANTUM) * QUANTUM


def rest_offsets(seq: SkeletonSequence) -> np.ndarray:
    """``float64 (J, 2)``: median child-minus-parent offset of every joint, pixels.

    The root's entry is its median position. Joints never seen get a zero offset.
    """
    parents = seq.topology.parents
    pos = seq.positions
    local = _skel_space_to_local(pos, parents)
    with warnings.catch_warnings():  # all-NaN columns: joints never seen
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(local, axis=0)
    return quantise(np.nan_to_num(med, nan=0.0))


def filled_positions(seq: SkeletonSequence, rest: np.ndarray) -> np.ndarray:
    """Positions with every missing joint placed at its parent plus its rest offset."""
    parents = seq.topology.parents
    out = pos = quantise(seq.positions)  # a new array: filled in place below
    rest_abs = np.zeros_like(rest)
    for j, p in enumerate(parents):
        rest_abs[j] = rest[j] if p < 0 else rest_abs[p] + rest[j]
    missing_root = np.isnan(out[:, 0, 0])
    if missing_root.any():
        # Place the root so the known joints sit where the rest pose puts them.
        known = ~np.isnan(pos[..., 0])
        shift = np.where(known[..., None], pos - rest_abs[None], 0.0).sum(axis=1)
        count = known.sum(axis=1)[:, None]
        shift = np.divide(shift, count, out=np.zeros_like(shift), where=count > 0)
        out[missing_root, 0] = quantise(rest_abs[0] + shift[missing_root])
    for j, p in enumerate(parents):
        if p >= 0:
            m = np.isnan(out[:, j, 0])
            out[m, j] = out[m, p] + rest[j]
    return out


def _skel_space_to_local(pos: np.ndarray, parents: np.ndarray) -> np.ndarray:
    local = pos.copy()
    for j, p in enumerate(parents):  # a joint at a time: no temporaries of the whole sequence
        if p >= 0:
            np.subtract(pos[:, j], pos[:, p], out=local[:, j])
    return local


def _translation_matrix(x: float, y: float) -> Gf.Matrix4d:
    return Gf.Matrix4d(1.0).SetTranslateOnly(Gf.Vec3d(x, y, 0.0))


def author_skeleton(stage: Usd.Stage, seq: SkeletonSequence, *, root_name: str = ROOT_NAME,
                    footage: Footage | None = None) -> Usd.Prim:
    """Author ``seq`` as SkelRoot/Skeleton/SkelAnimation under ``</root_name>``."""
    _require_schema()
    w, h = seq.image_size
    k = SCENE_HEIGHT / h
    root = UsdSkel.Root.Define(stage, Sdf.Path(f"/{root_name}"))
    rprim = root.GetPrim()
    rprim.ApplyAPI(SKELETON_API)
    rprim.CreateAttribute(ATTR_IMAGE_SIZE, Sdf.ValueTypeNames.Int2, variability=Sdf.VariabilityUniform).Set(Gf.Vec2i(w, h))
    rprim.CreateAttribute(ATTR_PIXEL_SCALE, Sdf.ValueTypeNames.Double, variability=Sdf.VariabilityUniform).Set(k)
    rprim.CreateAttribute(ATTR_ORIGIN, Sdf.ValueTypeNames.String, variability=Sdf.VariabilityUniform).Set(seq.origin)
    level = level_of(seq.topology)
    if level:  # a rig's own skeleton has no level, and says nothing
        rprim.CreateAttribute(ATTR_LEVEL, Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set(level)
    if footage is not None:
        author_footage(rprim, footage)

    skel_path = rprim.GetPath().AppendChild(SKEL_NAME)
    skel = UsdSkel.Skeleton.Define(stage, skel_path)
    xf = UsdGeom.Xformable(skel)
    xf.AddTranslateOp().Set(Gf.Vec3d(0.0, h * k, 0.0))
    xf.AddRotateXOp().Set(180.0)
    xf.AddScaleOp().Set(Gf.Vec3f(k, k, k))
    topo = seq.topology
    joints = Vt.TokenArray(list(topo.paths))
    skel.CreateJointsAttr(joints)
    skel.CreateJointNamesAttr(Vt.TokenArray(list(topo.names)))
    rest = rest_offsets(seq)
    rest_abs = _local_to_skel_space(rest[None], topo.parents)[0]
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([_translation_matrix(*p) for p in rest_abs]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([_translation_matrix(*p) for p in rest]))
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())

    anim = UsdSkel.Animation.Define(stage, skel_path.AppendChild(ANIM_NAME))
    anim.CreateJointsAttr(joints)
    binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    n = topo.n_joints
    anim.CreateRotationsAttr(Vt.QuatfArray([Gf.Quatf(1.0)] * n))
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1.0, 1.0, 1.0)] * n))
    local = _skel_space_to_local(filled_positions(seq, rest), topo.parents)
    trans = np.zeros((seq.n_frames, n, 3), dtype=np.float32)
    trans[..., :2] = local
    t_attr = anim.CreateTranslationsAttr()
    c_attr = anim.GetPrim().CreateAttribute(ATTR_CONFIDENCE, Sdf.ValueTypeNames.FloatArray)
    v_attr = anim.GetPrim().CreateAttribute(ATTR_VISIBILITY, Sdf.ValueTypeNames.BoolArray)
    for i, frame in enumerate(seq.frames.tolist()):
        t = Usd.TimeCode(frame)
        t_attr.Set(Vt.Vec3fArray.FromNumpy(trans[i]), t)
        c_attr.Set(Vt.FloatArray.FromNumpy(seq.confidence[i]), t)
        v_attr.Set(Vt.BoolArray(seq.visible[i].tolist()), t)
    return rprim


def author_footage(prim: Usd.Prim, footage: Footage) -> None:
    """Apply ``SpriteFootageAPI`` on ``prim`` and author its attributes."""
    prim.ApplyAPI(FOOTAGE_API)
    uni = Sdf.VariabilityUniform
    prim.CreateAttribute(FOOTAGE_ATTRS["path"], Sdf.ValueTypeNames.String, variability=uni).Set(footage.path)
    prim.CreateAttribute(FOOTAGE_ATTRS["frame_range"], Sdf.ValueTypeNames.Int2, variability=uni).Set(Gf.Vec2i(*footage.frame_range))
    prim.CreateAttribute(FOOTAGE_ATTRS["resolution"], Sdf.ValueTypeNames.Int2, variability=uni).Set(Gf.Vec2i(*footage.resolution))
    prim.CreateAttribute(FOOTAGE_ATTRS["fps"], Sdf.ValueTypeNames.Double, variability=uni).Set(footage.fps)
    if footage.matte_path:
        prim.CreateAttribute(FOOTAGE_ATTRS["matte_path"], Sdf.ValueTypeNames.String, variability=uni).Set(footage.matte_path)
    if footage.color_space:
        prim.CreateAttribute(FOOTAGE_ATTRS["color_space"], Sdf.ValueTypeNames.String, variability=uni).Set(footage.color_space)
    if footage.decoded:
        prim.CreateAttribute(FOOTAGE_ATTRS["decoded"], Sdf.ValueTypeNames.IntArray,
                             variability=uni).Set(Vt.IntArray([int(v) for v in footage.decoded]))


def _local_to_skel_space(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    out = local.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            out[:, j] += out[:, p]
    return out


def set_stage_metadata(stage: Usd.Stage, fps: float, first: float, last: float,
                       provenance: dict | None = None) -> None:
    """Time and unit metadata every DCC reads, plus usdsprite's provenance."""
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(first)
    stage.SetEndTimeCode(last)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    info = {"version": usdsprite.__version__}
    info.update(provenance or {})
    layer = stage.GetRootLayer()
    layer.customLayerData = {"usdsprite": info}
    layer.documentation = f"Generated with usdsprite {usdsprite.__version__}"


def write_skeleton_stage(seq: SkeletonSequence, path, *, footage: Footage | None = None,
                         provenance: dict | None = None) -> Path:
    """Write ``seq`` as a skeleton stage at ``path`` (``.usda``/``.usdc``), atomically."""
    path = Path(path)
    if path.suffix.lower() not in WRITABLE_SUFFIXES:
        raise OutputError(f"output must end in {', '.join(WRITABLE_SUFFIXES)}", path=path)
    stage = Usd.Stage.CreateInMemory()
    prim = author_skeleton(stage, seq, footage=footage)
    stage.SetDefaultPrim(prim)
    set_stage_metadata(stage, seq.fps, float(seq.frames[0]), float(seq.frames[-1]), provenance)
    with atomic_output(path) as tmp:
        save_layer(lambda: stage.GetRootLayer().Export(str(tmp)), path)
    return path


def save_layer(write, path) -> None:
    """Run USD's ``Save``/``Export`` (``write``); its failure (a full disk, a file-size limit)
    becomes one :class:`OutputError` naming ``path``, not USD's own multi-line text."""
    try:
        ok = write()
    except Tf.ErrorException as exc:
        text = str(exc)
        cause = re.search(r"writing file: ([^'\n]*)", text)  # the system's reason, e.g. disk full
        found = re.findall(r"'([^']*)'", text)
        reason = cause.group(1) if cause else found[-1] if found else text.splitlines()[0]
        raise OutputError(f"USD could not write the file: {reason[:200]}", path=path) from None
    if not ok:
        raise OutputError("USD could not write the file", path=path)


def open_stage(path) -> Usd.Stage:
    """Open a USD file, turning USD's errors into one :class:`InputError` naming it."""
    _require_schema()
    path = Path(path)
    if not path.exists():
        raise InputError("file does not exist", path=path)
    hint = _import_hint(path)
    if hint:
        raise InputError(hint, path=path)
    if path.is_dir():
        raise InputError("is a folder, not a USD file", path=path)
    root_layer = open_layer(path)  # held, so that opening the stage reuses it
    from usdsprite.io.capture import captured_output
    try:
        with captured_output() as said:  # USD's warnings come as several lines from C++
            stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Exception as exc:  # pxr raises Tf.ErrorException with a multi-line text
        raise InputError(f"not a readable USD file: {_first_line(exc)}", path=path) from None
    del root_layer
    if stage is None:
        raise InputError("not a readable USD file", path=path)
    missing = re.findall(r"Could not open asset @([^@]*)@", said.text)
    if missing:
        raise InputError(f"it references {missing[0]}, which is not there (moved or renamed? put "
                         "it back beside this file, or make this file again)", path=path)
    for line in said.text.splitlines():
        if line.strip():  # anything else USD said: one line, not its block
            print(f"usdsprite: warning: USD: {line.strip()[:200]} [{path}]", file=sys.stderr)
            break
    return stage


LAYER_EXPANSION = 2.5  # memory per byte of layer on disk (a 3 GB sublayer took 6.4 GB)


def open_layer(path):
    """The root layer of the stage at ``path``, to hold (None when it is not a readable
    layer): while it is held, a stage that opens or references it reuses it rather than
    parsing the file again. A stage whose layers (the root's own size, then what it
    sublayers and references, read from the root layer alone) would not fit in memory once
    opened is refused first."""
    from usdsprite.core import budget
    path = Path(path)
    if not path.is_file():
        return None  # opening it says why
    size = path.stat().st_size
    what = f"opening {path.name}"
    advice = "give more memory (--max-memory or $USDSPRITE_MAX_MEMORY), or split the layers"
    budget.require(int(size * LAYER_EXPANSION), what, advice, path=path)
    try:
        with warnings.catch_warnings():
            layer = Sdf.Layer.FindOrOpen(str(path))
    except Tf.ErrorException:
        layer = None
    if layer is None:
        return None  # not readable as a layer: opening it says why
    for dep in layer.GetCompositionAssetDependencies():
        try:
            size += os.path.getsize(layer.ComputeAbsolutePath(dep))
        except OSError:
            pass  # a missing layer is reported when the stage opens
    budget.require(int(size * LAYER_EXPANSION), f"{what} with its sublayers and references "
                   f"({size / 1e9:.1f} GB on disk)", advice, path=path)
    return layer


#: What footage is called and how its files begin (EXR, PNG, JPEG, Matroska/WebM, AVI, TIFF).
FOOTAGE_SUFFIXES = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm", ".mxf", ".exr", ".png",
                    ".jpg", ".jpeg", ".tif", ".tiff", ".dpx")
FOOTAGE_MAGIC = (b"\x76\x2f\x31\x01", b"\x89PNG", b"\xff\xd8\xff", b"\x1a\x45\xdf\xa3", b"RIFF",
                 b"II*\x00", b"MM\x00*")


def _import_hint(path: Path) -> str | None:
    """What to run first when a command that reads stages is given the file it came from."""
    name = path.name
    if path.is_dir():
        if any(path.glob("*_keypoints.json")) or any(path.glob("*.json")):
            return (f"this is a folder of keypoint files, not a USD stage: import it first with "
                    f"`usdsprite import keypoints {name} -o {name}.usda`")
        return None
    try:
        with open(path, "rb") as f:
            head = f.read(64).lstrip()
    except OSError:
        return None
    stem = path.with_suffix(".usda").name
    if path.suffix.lower() in FOOTAGE_SUFFIXES or head[4:8] == b"ftyp" or head.startswith(FOOTAGE_MAGIC):
        return (f"this is footage, not a USD stage: track it first with `usdsprite track {name} "
                f"-o {stem}` (the source), then match that stage")
    if path.suffix.lower() == ".bvh" or head.upper().startswith(b"HIERARCHY"):
        return f"this is a BVH file, not a USD stage: import it first with `usdsprite import bvh {name} -o {stem}`"
    if path.suffix.lower() == ".json" or head.startswith((b"{", b"[")):
        if head.replace(b" ", b"").replace(b"\n", b"").startswith(b'{"target_frames":'):
            return ("this is match's JSON remap, not a USD stage: give the remap stage match "
                    f"wrote beside it (`match -o {stem}`)")
        return (f"this is a JSON file, not a USD stage: keypoints are imported first with "
                f"`usdsprite import keypoints {name} -o {stem}`")
    return None


def _first_line(exc: Exception) -> str:
    try:
        text = str(exc)
    except UnicodeDecodeError:  # USD quotes the garbage it could not parse
        return "the file holds bytes that are not text"
    if isinstance(exc, UnicodeDecodeError):
        return "the file holds bytes that are not text"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    text = lines[-1] if lines else type(exc).__name__
    return text[:300]


def find_skel_root(stage: Usd.Stage, path) -> Usd.Prim:
    """The default prim if it is a SkelRoot, else the only SkelRoot in the stage."""
    prim = stage.GetDefaultPrim()
    if prim and prim.IsA(UsdSkel.Root):
        return prim
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    if len(roots) == 1:
        return roots[0]
    if not roots:
        raise InputError("no SkelRoot in the stage; is this a skeleton stage?", path=path)
    names = ", ".join(f"<{p.GetPath()}>" for p in roots)
    raise InputError(f"several SkelRoots ({names}) and the default prim is none of them", path=path)


def find_skeleton(root: Usd.Prim, path) -> UsdSkel.Skeleton:
    skels = [p for p in Usd.PrimRange(root) if p.IsA(UsdSkel.Skeleton)]
    if not skels:
        raise InputError("no Skeleton below the SkelRoot", path=path, where=f"<{root.GetPath()}>")
    if len(skels) > 1:
        names = ", ".join(f"<{p.GetPath()}>" for p in skels)
        raise InputError(f"several Skeletons below the SkelRoot: {names}", path=path)
    return UsdSkel.Skeleton(skels[0])


def _authored_dir(prim: Usd.Prim, key: str) -> Path:
    """The folder of the layer whose opinion of footage attribute ``key`` wins."""
    stack = prim.GetAttribute(FOOTAGE_ATTRS[key]).GetPropertyStack(Usd.TimeCode.Default())
    layer = stack[0].layer if stack else prim.GetStage().GetRootLayer()
    return Path(layer.realPath).parent


def read_footage(prim: Usd.Prim) -> Footage | None:
    """The footage recorded on ``prim`` by ``SpriteFootageAPI``, or None."""
    if not prim.HasAPI(FOOTAGE_API):
        return None

    def get(key):
        attr = prim.GetAttribute(FOOTAGE_ATTRS[key])
        return attr.Get() if attr else None

    path = get("path")
    matte = get("matte_path")
    where = f"<{prim.GetPath()}>"
    if not path:
        raise InputError(f"SpriteFootageAPI without {FOOTAGE_ATTRS['path']}", where=where)
    # relative to the layer that says it: a take's own, when a library references the take
    resolved = str(_authored_dir(prim, "path") / path)  # an absolute path stays as it is
    matte_path = str(_authored_dir(prim, "matte_path") / matte) if matte else ""
    try:
        return Footage(resolved, tuple(get("frame_range")), tuple(get("resolution")),
                       get("fps"), matte_path, get("color_space") or "",
                       tuple(int(v) for v in (get("decoded") or ())))
    except (TypeError, InputError) as exc:
        raise InputError(f"incomplete footage data: {exc}", where=where) from exc


def _stacked(arrays, dtype) -> np.ndarray:
    """Vt arrays of one element type as one flat numpy array, through their buffers, joined
    as they are (converting each array first takes several times as long)."""
    return np.frombuffer(b"".join(arrays), dtype=dtype)


def _samples(attr: Usd.Attribute, times: list) -> list:
    """``attr``'s value at each of ``times``. When its one opinion is time samples in one
    layer at exactly those times (what usdsprite and most exporters write), they are taken
    from that layer whole, faster than resolving each frame. Anything else (several layers, value clips, blocks, other
    sample times) is resolved by USD frame by frame."""
    stack = attr.GetPropertyStack(Usd.TimeCode.Default())
    if len(stack) == 1 and attr.GetResolveInfo().GetSource() == Usd.ResolveInfoSourceTimeSamples:
        found = stack[0].GetInfo("timeSamples")
        values = list(found.values())
        if list(found) == times and values and hasattr(values[0], "__len__") \
                and len(set(map(type, values))) == 1:
            return values
    query = Usd.AttributeQuery(attr)  # resolved once: half the time of attr.Get per frame
    return [query.Get(t) for t in times]


def _lengths(values: list) -> np.ndarray:
    """The length of each value, 0 for None (a frame with no value)."""
    try:
        return np.fromiter(map(len, values), np.int64, len(values))  # none is None: at C speed
    except TypeError:
        return np.array([0 if v is None else len(v) for v in values], dtype=np.int64)


def _unit(attr: Usd.Attribute, one) -> bool:
    """Whether ``attr`` holds ``one`` for every joint at every time (no samples)."""
    if attr.GetNumTimeSamples():
        return False
    value = attr.Get()
    return value is not None and all(v == one for v in value)


def skel_space_positions(query: UsdSkel.SkeletonQuery, times: list, n_j: int, path=None,
                         where=None) -> np.ndarray:
    """``(len(times), n_j, 2)`` joint positions as UsdSkel evaluates them (skel space)."""
    # a block of frames at a time: the 4x4 transforms are 16 times the positions kept (a
    # 216,000-frame source made 0.8 GB of them at once, all memory the kernel had to fault in)
    pos = np.empty((len(times), n_j, 2))
    for b in range(0, len(times), 4096):
        xforms = [query.ComputeJointSkelTransforms(Usd.TimeCode(t)) for t in times[b:b + 4096]]
        for t, x in zip(times[b:], xforms):
            if len(x) != n_j:
                raise InputError(f"{len(x)} joint transforms at frame {int(t)}, topology has "
                                 f"{n_j}", path=path, where=where)
        pos[b:b + len(xforms)] = _stacked(xforms, np.float64).reshape(-1, n_j, 4, 4)[:, :, 3, :2]
    return pos


def _joint_positions(anim: UsdSkel.Animation, query: UsdSkel.SkeletonQuery, topo: Topology,
                     width: int, order, times: list, path, where) -> np.ndarray:
    """Skel-space joint positions. With no rotation or scale anywhere (identity rotations and
    unit scales, no time samples: how usdsprite writes them) a joint's skel-space transform
    is the sum of its own and its ancestors' translations, added in UsdSkel's order and in
    doubles as UsdSkel does (the same numbers bit for bit, tested): a third of the time of
    UsdSkel's evaluation (0.4 s for 54,000 frames). Any rotation or scale (a DCC's
    re-export) goes through UsdSkel. ``width``: the animation's joint count; ``order``: the
    topology's joints among them (None when they are the same)."""
    translations = anim.GetTranslationsAttr()
    if not (translations.GetTypeName() == Sdf.ValueTypeNames.Float3Array
            and _unit(anim.GetRotationsAttr(), Gf.Quatf(1.0)) and _unit(anim.GetScalesAttr(), Gf.Vec3h(1.0))):
        return skel_space_positions(query, times, topo.n_joints, path, where)
    values = _samples(translations, times)
    sizes = _lengths(values)
    if (sizes != width).any():
        i = int(np.argmax(sizes != width))
        raise InputError(f"{sizes[i]} joint translations at frame {int(times[i])}, "
                         f"the animation has {width} joints", path=path, where=where)
    local = _stacked(values, np.float32).reshape(len(times), width, 3)
    if order is not None:
        local = local[:, order]
    return _local_to_skel_space(local[..., :2].astype(np.float64), topo.parents)


def read_skeleton_stage(path) -> tuple[SkeletonSequence, Footage | None]:
    """Read a skeleton stage written by usdsprite (or re-exported by a DCC).

    Positions come from ``UsdSkel``'s own evaluation (joint skel-space
    transforms), so a DCC that rewrote the joints with rotations still reads
    correctly. Returns the sequence and the footage, if recorded.
    """
    path = Path(path)
    stage = open_stage(path)
    return read_skeleton_root(find_skel_root(stage, path), path)


def level_mismatch(root: Usd.Prim, topo: Topology) -> str:
    """What is wrong with the SkelRoot's ``sprite:level`` for joints ``topo`` (nothing when
    it is their level, or not recorded, as in a stage older than the levels)."""
    attr = root.GetAttribute(ATTR_LEVEL)
    said = str(attr.Get() or "") if attr else ""
    if said and said != level_of(topo):
        return f"{ATTR_LEVEL} says {said!r}, and the joints are {level_of(topo) or 'no level'!r}"
    return ""


def read_skeleton_root(root: Usd.Prim, path) -> tuple[SkeletonSequence, Footage | None]:
    """:func:`read_skeleton_stage` of one SkelRoot of an open stage (a take of a library)."""
    stage = root.GetStage()
    skel = find_skeleton(root, path)
    where = f"<{skel.GetPath()}>"
    try:
        topo = Topology(tuple(skel.GetJointsAttr().Get() or ()))
        check_detail(topo)
    except UsdSpriteError as exc:
        raise InputError(f"bad joint topology: {exc}", path=path, where=where) from exc
    wrong = level_mismatch(root, topo)
    if wrong:
        raise InputError(wrong, path=path, where=f"<{root.GetPath()}>")
    cache = UsdSkel.Cache()
    query = cache.GetSkelQuery(skel)
    if not query:
        raise InputError("UsdSkel cannot evaluate this Skeleton", path=path, where=where)
    anim_q = query.GetAnimQuery()
    if not anim_q:
        raise InputError("Skeleton has no valid skel:animationSource (or SkelBindingAPI is "
                         "missing, which makes every frame the rest pose)", path=path, where=where)
    anim = UsdSkel.Animation(anim_q.GetPrim())
    awhere = f"<{anim.GetPath()}>"
    for getter, name in ((anim.GetTranslationsAttr, "translations"),
                         (anim.GetRotationsAttr, "rotations"), (anim.GetScalesAttr, "scales")):
        if not getter().HasAuthoredValue():
            raise InputError(f"SkelAnimation has no {name} authored, so UsdSkel reads the rest "
                             "pose for every frame", path=path, where=awhere)
    times = list(anim.GetTranslationsAttr().GetTimeSamples())
    if not times:
        raise InputError("SkelAnimation has no time samples", path=path, where=awhere)
    fractional = np.flatnonzero(np.mod(times, 1.0) != 0)
    if len(fractional):
        raise InputError(f"time code {times[fractional[0]]} is not a whole frame number",
                         path=path, where=awhere)
    n_j = topo.n_joints
    anim_joints = list(anim.GetJointsAttr().Get() or ())
    order = None
    if anim_joints != list(topo.paths):
        missing = set(topo.paths) - set(anim_joints)
        if missing:
            raise InputError(f"SkelAnimation lacks joints {sorted(missing)[:3]}", path=path, where=awhere)
        order = [anim_joints.index(p) for p in topo.paths]
    pos = _joint_positions(anim, query, topo, len(anim_joints), order, times, path, awhere)
    conf = np.ones((len(times), n_j), dtype=np.float32)
    vis = np.ones((len(times), n_j), dtype=bool)
    for name, out in ((ATTR_CONFIDENCE, conf), (ATTR_VISIBILITY, vis)):
        attr = anim.GetPrim().GetAttribute(name)
        if not attr:
            continue
        values = _samples(attr, times)
        lengths = _lengths(values)
        have = np.flatnonzero([v is not None for v in values]) if (lengths == 0).any() \
            else np.arange(len(values))
        if not len(have):
            continue
        # per joint of the topology, or of the animation's own joint order
        sizes = lengths[have]
        width = int(sizes[0])
        if (sizes != width).any() or width not in (n_j, len(anim_joints)):
            i = int(np.argmax(sizes != width))
            raise InputError(f"{name} has {sizes[i]} entries at frame {int(times[have[i]])}, "
                             f"topology has {n_j} joints", path=path, where=awhere)
        arr = _stacked(values if len(have) == len(values) else [values[i] for i in have],
                       out.dtype).reshape(len(have), width)
        out[have] = arr[:, order] if order is not None and width == len(anim_joints) else arr
    if not np.all(np.isfinite(pos)):
        f, j = np.argwhere(~np.isfinite(pos).all(axis=2))[0]
        raise InputError(f"joint {topo.names[j]!r} has a non-finite position at frame {int(times[f])}",
                         path=path, where=awhere)
    pos = quantise(pos)
    pos[(conf == 0) & ~vis] = np.nan
    size_attr = root.GetAttribute(ATTR_IMAGE_SIZE)
    size = size_attr.Get() if size_attr else None
    footage = read_footage(root)
    if size is None or size[0] <= 0:
        if footage is None:
            raise InputError(f"no {ATTR_IMAGE_SIZE} on the SkelRoot (not a usdsprite skeleton "
                             "stage?)", path=path, where=f"<{root.GetPath()}>")
        size = footage.resolution
    origin_attr = root.GetAttribute(ATTR_ORIGIN)
    try:
        seq = SkeletonSequence(
            topo, np.array(times, dtype=np.int64), pos, conf, vis,
            stage.GetTimeCodesPerSecond(), (int(size[0]), int(size[1])),
            (origin_attr.Get() or "") if origin_attr else "")
    except InputError as exc:
        exc.path = exc.path or str(path)
        raise
    return seq, footage

