"""Libraries of takes in USD: ``usdsprite library takes/*.usda -o takes.usda``, and the takes
a match, a render or an export reads.

A library stage is composed the USD way: its default prim ``</Library>`` (a Scope with
``SpriteLibraryAPI``) has one child per take, a SkelRoot named after the take that
references the take's own skeleton stage. The take's skeleton, footage and matte come
through the reference, so the library is a few lines however long the takes are, a DCC
shows every take under one prim, and an opinion authored on a take prim in the library
(another footage path, say) is what every usdsprite command reads. A take's footage path
stays relative to the take's own stage, which said it.

A :class:`TakeRef` is where a take is read from: a stage and the SkelRoot's path in it (the
default prim for a plain take stage). ``match`` takes several ``--source`` stages, each a
take or a library, and the remap records the takes it was matched against, so the other
commands read the same frames from the same takes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from pxr import Sdf, Tf, Usd, UsdGeom, UsdSkel

import usdsprite.formats.usd_schema  # noqa: F401  (the schema, known before any stage opens)
from usdsprite.core.footage import Footage
from usdsprite.core.skeleton import SkeletonSequence
from usdsprite.errors import InputError, OutputError
from usdsprite.formats import usdskel as fmt
from usdsprite.io.atomic import atomic_output

LIBRARY_API = "SpriteLibraryAPI"
LIBRARY_ROOT = "Library"


@dataclass(frozen=True)
class TakeRef:
    """Where a take is read from: ``stage`` and its SkelRoot ``prim`` ("" = the default prim)."""

    name: str
    stage: Path
    prim: str = ""

    def __str__(self) -> str:
        return f"{self.stage}{'<' + self.prim + '>' if self.prim else ''}"


@dataclass(frozen=True)
class Take:
    """A take as read: its reference, skeletons and footage (None when none is recorded)."""

    ref: TakeRef
    sequence: SkeletonSequence
    footage: Footage | None


def is_library(stage: Usd.Stage) -> bool:
    prim = stage.GetDefaultPrim()
    return bool(prim) and prim.HasAPI(LIBRARY_API)


def take_name(path: Path) -> str:
    """A take's name from its file: the file name without ``.usda``, as a prim name."""
    return Tf.MakeValidIdentifier(Path(path).name.split(".")[0])


def _opened(path, stages: dict) -> Usd.Stage:
    """The stage at ``path``, opened once per ``stages`` (a cache the caller keeps)."""
    path = Path(path)
    if path not in stages:
        stages[path] = fmt.open_stage(path)
    return stages[path]


def refs_of(paths, stages: dict | None = None) -> list[TakeRef]:
    """The takes named by ``paths``: a take stage is one take; a library stage gives its
    children, in order. ``stages``: the stages opened, kept for :func:`read_takes`."""
    stages = {} if stages is None else stages
    out = []
    for path in paths:
        path = Path(path)
        stage = _opened(path, stages)
        if is_library(stage):
            children = [c for c in stage.GetDefaultPrim().GetChildren()]
            if not children:
                raise InputError("the library has no takes", path=path,
                                 where=f"<{stage.GetDefaultPrim().GetPath()}>")
            out += [TakeRef(c.GetName(), path, str(c.GetPath())) for c in children]
        else:
            out.append(TakeRef(take_name(path), path))
    return out


def _root(ref: TakeRef, stages: dict) -> Usd.Prim:
    stage = _opened(ref.stage, stages)
    if not ref.prim:
        return fmt.find_skel_root(stage, ref.stage)
    root = stage.GetPrimAtPath(ref.prim)
    if not root or not root.IsA(UsdSkel.Root):
        raise InputError(f"take {ref.name!r} is not there: no SkelRoot at <{ref.prim}>", path=ref.stage)
    return root


def _needed(footage, ref: TakeRef, root: Usd.Prim):
    if footage is None:
        raise InputError(f"take {ref.name!r} records no footage (SpriteFootageAPI): track it "
                         "from footage first", path=ref.stage, where=f"<{root.GetPath()}>")
    return footage


def read_takes(refs: list[TakeRef], need_footage: bool = False, stages: dict | None = None) -> list[Take]:
    """Every take of ``refs`` read, each stage opened once (``stages``: those already open).
    Refused in one line: a take missing on disk, two takes of one name, or the same footage
    in two takes."""
    stages = {} if stages is None else stages
    takes = []
    for ref in refs:
        root = _root(ref, stages)
        seq, footage = fmt.read_skeleton_root(root, ref.stage)
        takes.append(Take(ref, seq, _needed(footage, ref, root) if need_footage else footage))
    _check_distinct(takes)
    return takes


def takes_of(paths, need_footage: bool = False) -> list[Take]:
    """Every take the stages ``paths`` name (takes or libraries), read; each stage opened once."""
    stages: dict = {}
    return read_takes(refs_of(paths, stages), need_footage, stages)


def footage_of(refs: list[TakeRef]) -> list[Footage]:
    """The footage each take records, without reading its skeletons (what render and the
    exports need of a remap's takes)."""
    stages: dict = {}
    out = []
    for ref in refs:
        root = _root(ref, stages)
        out.append(_needed(fmt.read_footage(root), ref, root))
    return out


def _check_distinct(takes: list[Take]) -> None:
    names, footage = {}, {}
    for take in takes:
        if take.ref.name in names:
            raise InputError(f"two takes are named {take.ref.name!r} ({names[take.ref.name]} and "
                             f"{take.ref}): make a library (`usdsprite library`) or rename one",
                             path=take.ref.stage)
        names[take.ref.name] = take.ref
        if take.footage is None:
            continue
        key = os.path.normpath(os.path.abspath(take.footage.path))
        if key in footage:
            raise InputError(f"takes {footage[key]!r} and {take.ref.name!r} are the same footage "
                             f"({take.footage.path}): give each take once", path=take.ref.stage)
        footage[key] = take.ref.name


def _asset(path: Path, here: Path) -> str:
    rel = os.path.relpath(Path(path).resolve(), here.resolve())
    return rel if rel.startswith("..") else f"./{rel}"


def write_library(paths, out_path, command: str = "") -> list[Take]:
    """Write the library stage of the take stages ``paths`` (or other libraries' takes) as
    ``out_path``, atomically, after reading every take and checking that they make one
    library (one skeleton layout, frame rate and image size; footage recorded, each once)."""
    from usdsprite.errors import MatchError
    from usdsprite.match.takes import library
    out_path = Path(out_path)
    if out_path.suffix.lower() not in fmt.WRITABLE_SUFFIXES:
        raise OutputError(f"output must end in {', '.join(fmt.WRITABLE_SUFFIXES)}", path=out_path)
    stages: dict = {}
    refs = refs_of(paths, stages)
    if any(r.stage.resolve() == out_path.resolve() for r in refs):
        raise InputError("the library would replace one of its own takes: write it elsewhere",
                         path=out_path)
    takes = read_takes(refs, True, stages)
    try:
        library([(t.ref.name, t.sequence) for t in takes], 1)
    except MatchError as exc:
        raise InputError(str(exc), path=out_path) from None
    first = takes[0].sequence
    with atomic_output(out_path) as tmp:
        tmp.unlink()
        stage = Usd.Stage.CreateNew(str(tmp))
        root = UsdGeom.Scope.Define(stage, f"/{LIBRARY_ROOT}").GetPrim()
        root.ApplyAPI(LIBRARY_API)
        stage.SetDefaultPrim(root)
        here = out_path.parent
        for take in takes:
            prim = stage.DefinePrim(root.GetPath().AppendChild(take.ref.name), "SkelRoot")
            target = Sdf.Path(take.ref.prim) if take.ref.prim else Sdf.Path()
            if take.ref.prim:  # a take of another library: that library's opinions come too
                prim.GetReferences().AddReference(_asset(take.ref.stage, here), target)
            else:
                prim.GetReferences().AddReference(_asset(take.ref.stage, here))
        start = min(int(t.sequence.frames[0]) for t in takes)
        end = max(int(t.sequence.frames[-1]) for t in takes)
        fmt.set_stage_metadata(stage, first.fps, start, end, {"command": command})
        fmt.save_layer(stage.GetRootLayer().Save, out_path)
    return takes
