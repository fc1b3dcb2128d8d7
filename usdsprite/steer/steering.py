"""The steering file, the command that reproduces a steered remap, and the approval.

A steering file (JSON) is what a supervisor decided for a shot: the pins, the excluded
source ranges, the joint weights, and the rest of the match settings as they were, so the
file alone says how the shot is matched::

    {"usdsprite_steering": 1,
     "pins": [[1010, 57]], "exclude": [[200, 260]], "joint_weights": [["l_ankle", 0.0]],
     "settings": {"jump_penalty": 0.4, "freeze_penalty": 0.2, ...}}

``match --steering FILE``, a batch shot's ``steering = "FILE"`` and the steering page's
*Save* all match with exactly these settings and record the same command (:func:`command`:
``usdsprite match ... --steering FILE``, paths relative to the remap's folder), so each
writes the same remap, byte for byte.

The approval is the remap stage's ``customLayerData["usdsprite"]["approval"]``: who, when,
and the SHA-256 of the settings and of the picks it approved. It holds while the remap's
settings and picks are the ones approved (:func:`approval_of` says whether).
"""

from __future__ import annotations

import getpass
import hashlib
import json
import os
import shlex
import shutil
from datetime import datetime, timezone
from pathlib import Path

from usdsprite.errors import InputError, MatchError, OutputError
from usdsprite.io.atomic import atomic_output

FORMAT_KEY = "usdsprite_steering"
VERSION = 1
#: The settings the page steers by hand, kept at the top of the file.
STEERED = ("pins", "exclude", "joint_weights")


def steering_doc(settings) -> dict:
    """The steering file's content for :class:`~usdsprite.match.MatchSettings` ``settings``."""
    d = settings.as_dict()
    return {FORMAT_KEY: VERSION, **{k: d.pop(k) for k in STEERED}, "settings": d}


def write_steering(path, settings) -> Path:
    """Write the steering file of ``settings`` at ``path``, atomically."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise OutputError("a steering file ends in .json", path=path)
    doc = steering_doc(settings)
    rest = doc.pop("settings")
    # the steering a key a line, the other settings one a line: diffs show what changed
    lines = [f" {json.dumps(k)}: {json.dumps(v)}" for k, v in doc.items()]
    lines.append(' "settings": {\n' + ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}"
                                               for k, v in rest.items()) + "\n }")
    with atomic_output(path) as tmp:
        tmp.write_text("{\n" + ",\n".join(lines) + "\n}\n", encoding="utf-8")
    return path


def read_steering(path):
    """The :class:`~usdsprite.match.MatchSettings` a steering file holds; one line naming the
    file for anything wrong with it."""
    from usdsprite.match import MatchSettings
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such steering file", path=path) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a steering file (JSON): {str(exc)[:100]}", path=path) from None
    if not isinstance(doc, dict) or doc.get(FORMAT_KEY) != VERSION:
        raise InputError(f"not a steering file: it needs \"{FORMAT_KEY}\": {VERSION} (written by "
                         "usdsprite steer's Save)", path=path)
    unknown = sorted(set(doc) - {FORMAT_KEY, "settings", *STEERED})
    if unknown:
        raise InputError(f"unknown steering key {unknown[0]!r} ({', '.join(STEERED)}, settings)",
                         path=path)
    settings = doc.get("settings", {})
    if not isinstance(settings, dict):
        raise InputError("\"settings\" must be an object of match settings", path=path)
    clash = sorted(set(settings) & set(STEERED))
    if clash:
        raise InputError(f"{clash[0]!r} is given twice (at the top and in \"settings\")", path=path)
    try:
        return MatchSettings.from_dict({**settings, **{k: doc[k] for k in STEERED if k in doc}})
    except (MatchError, TypeError, ValueError) as exc:
        raise InputError(str(exc).split(" [")[0], path=path) from None


def _rel(path, here: Path) -> str:
    return os.path.relpath(Path(path).resolve(), here)


def command(sources, target, remap, steering, json_path=None) -> str:
    """The ``usdsprite match`` command that makes ``remap`` from the steering file, run in
    the remap's folder: what every steered remap records, however it was made."""
    here = Path(remap).resolve().parent
    argv = ["usdsprite", "match"]
    for s in sources:
        argv += ["--source", _rel(s, here)]
    argv += ["--target", _rel(target, here), "-o", Path(remap).name]
    if json_path:
        argv += ["--json", _rel(json_path, here)]
    return shlex.join(argv + ["--steering", _rel(steering, here)])


def default_steering_path(remap) -> Path:
    """Where the page saves a remap's steering: beside it, ``REMAP.steering.json``."""
    remap = Path(remap)
    return remap.with_name(f"{remap.stem}.steering.json")


def undo_path(remap) -> Path:
    """Where the remap a save replaced is kept: ``REMAP.undo.usda`` (a stage like any)."""
    remap = Path(remap)
    return remap.with_name(f"{remap.stem}.undo{remap.suffix}")


def keep_previous(remap) -> Path | None:
    """Copy ``remap`` to its undo file (whole, then renamed) before it is replaced."""
    remap = Path(remap)
    if not remap.exists():
        return None
    undo = undo_path(remap)
    with atomic_output(undo) as tmp:
        shutil.copyfile(remap, tmp)
    return undo


def file_hash(path) -> str:
    """SHA-256 of a file's bytes (what the page's saves compare, to lose no edit)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def remap_hashes(remap) -> dict:
    """SHA-256 of a :class:`~usdsprite.formats.remap.RemapFile`'s settings (as recorded) and
    of its picks (target frame, take and source frame of every frame)."""
    settings = json.dumps(remap.settings, sort_keys=True)
    picks = json.dumps([remap.target_frames.tolist(), remap.source_takes.tolist(),
                        remap.source_frames.tolist()])
    return {"settings_sha256": hashlib.sha256(settings.encode()).hexdigest(),
            "picks_sha256": hashlib.sha256(picks.encode()).hexdigest()}


def approve(remap_path, who: str | None = None, when: datetime | None = None) -> dict:
    """Record the approval of the remap at ``remap_path`` in it (the previous file kept as
    its undo file); return the approval."""
    from pxr import Sdf

    from usdsprite.formats.remap import read_remap_stage
    from usdsprite.formats.usdskel import save_layer
    remap_path = Path(remap_path)
    remap = read_remap_stage(remap_path)
    approval = {"by": who or getpass.getuser(),
                "at": (when or datetime.now(timezone.utc)).isoformat(timespec="seconds"),
                **remap_hashes(remap)}
    layer = Sdf.Layer.OpenAsAnonymous(str(remap_path))
    if layer is None:
        raise InputError("cannot open the remap to approve it", path=remap_path)
    data = dict(layer.customLayerData)
    data["usdsprite"] = {**dict(data.get("usdsprite", {})), "approval": approval}
    layer.customLayerData = data
    keep_previous(remap_path)
    with atomic_output(remap_path) as tmp:
        save_layer(lambda: layer.Export(str(tmp)), remap_path)
    return approval


def approval_of(remap_path, remap=None) -> dict | None:
    """The remap's approval with ``"holds"``: whether the settings and picks it approved are
    the remap's (a remap matched again since loses it); None if it was never approved."""
    from pxr import Sdf

    from usdsprite.formats.remap import read_remap_stage
    layer = Sdf.Layer.OpenAsAnonymous(str(remap_path))  # as on disk now, not a layer held
    info = dict(layer.customLayerData.get("usdsprite", {})) if layer else {}
    approval = info.get("approval")
    if not approval:
        return None
    approval = dict(approval)
    now = remap_hashes(remap or read_remap_stage(remap_path))
    approval["holds"] = all(approval.get(k) == v for k, v in now.items())
    return approval
