"""The batch manifest (TOML): shots, each a source, a target, settings and an output folder.

    [defaults]
    match = { freeze_penalty = 0.2 }
    render = { compression = "zip", start = 1001, chunk = 50 }

    [[shot]]
    name = "sh010"
    source = { footage = "plates/sh010.####.exr", init = "sh010_init.json" }   # or { stage = "src.usda" }
    # (without init the person detector and the landmark model start the tracking)
    # a long take is tracked in chunks over the farm's workers: track_chunk = 1500 frames each,
    # track_overlap = 48 shared by consecutive chunks (with the landmark model, the default)
    # several takes, matched as one library: an array of such tables (a stage may be a library)
    # source = [{ stage = "takes/walk1.usda" }, { footage = "plates/walk2.####.exr", init = "w2.json" }]
    target = { bvh = "walk.bvh", fps = 24, view = "front" }                    # or keypoints / usdskel / stage
    output = "out/sh010"
    # steering = "out/sh010/remap.steering.json"  # what usdsprite steer saved: the shot is
    # matched with its settings (and no match table of its own), as the page saved it
    # approved_only: see `usdsprite batch --approved-only`

The whole manifest is checked before anything runs; every problem is reported with the
shot and the key. Relative paths are relative to the manifest's folder.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from usdsprite.errors import CheckFailed, InputError, UsdSpriteError

SOURCE_KEYS = {"stage", "footage", "init", "keys", "occluded", "first_frame", "fps", "matte", "model",
               "mirror", "detail", "colorspace", "track_chunk", "track_overlap"}
TARGET_KINDS = {"bvh", "keypoints", "usdskel", "stage"}
TARGET_KEYS = TARGET_KINDS | {"fps", "view", "azimuth", "elevation", "projection", "image_size",
                              "joint_map", "format", "first_frame", "camera", "person", "video"}
SHOT_KEYS = {"name", "source", "target", "output", "match", "render", "report", "steering"}


@dataclass(frozen=True)
class Shot:
    name: str
    source: tuple  #: the source's takes: one table each (``stage``, or ``footage`` + ``init``)
    target: dict
    output: Path
    match: dict = field(default_factory=dict)
    render: dict = field(default_factory=dict)
    report: bool = True
    steering: str | None = None  #: the steering file the match settings come from




def _paths(d: dict, keys, base: Path) -> dict:
    out = dict(d)
    for k in keys:
        if k in out and isinstance(out[k], str):
            out[k] = str((base / out[k]) if not Path(out[k]).is_absolute() else Path(out[k]))
    return out


def _render_keys() -> set[str]:
    """A shot's render keys: every :class:`~usdsprite.render.RenderSettings` field but where
    frames may go (``follow_links``), and the farm's ``chunk``."""
    from dataclasses import fields

    from usdsprite.render import RenderSettings
    return {f.name for f in fields(RenderSettings)} - {"follow_links"} | {"chunk"}


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read the manifest: {exc.strerror}", path=path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid TOML: {exc}", path=path) from None


def _defaults(doc: dict, problems: list[str]) -> dict:
    problems += [f"unknown top-level key {k!r} (expected [defaults] and [[shot]])"
                 for k in sorted(set(doc) - {"defaults", "shot"})]
    defaults = doc.get("defaults", {})
    if not isinstance(defaults, dict):
        problems.append("[defaults] must be a table")
        return {}
    problems += [f"[defaults]: unknown key {k!r}"
                 for k in sorted(set(defaults) - {"match", "render", "allow_outside"})]
    return defaults


def _table(raw: dict, name: str, keys: set, label: str, problems: list[str]) -> dict:
    """The shot's table ``name`` ({} when it is not one), its unknown keys said."""
    table = raw.get(name)
    if not isinstance(table, dict):
        problems.append(f"{label}: '{name}' must be a table")
        return {}
    problems += [f"{label}: {name}: unknown key {k!r}" for k in sorted(set(table) - keys)]
    return table


def _sources(raw: dict, label: str, base: Path, problems: list[str]) -> tuple:
    """The shot's source tables: ``source`` as one table or an array of them (the takes of a
    library)."""
    given = raw.get("source")
    if isinstance(given, list):
        if not given:
            problems.append(f"{label}: 'source' is an empty array: give at least one take")
        return tuple(_source({"source": one}, f"{label}: take {i + 1}", base, problems)
                     for i, one in enumerate(given))
    return (_source(raw, label, base, problems),)


def _source(raw: dict, label: str, base: Path, problems: list[str]) -> dict:
    src = _table(raw, "source", SOURCE_KEYS, label, problems)
    if ("stage" in src) == ("footage" in src):
        problems.append(f"{label}: source needs exactly one of 'stage' or 'footage' (+ 'init')")
    if "footage" in src and "init" not in src and src.get("model") == "none":
        problems.append(f"{label}: source: 'footage' tracked by the flow alone (model = \"none\") "
                        "needs 'init' (without it the person detector and the model start it)")
    if "colorspace" in src:
        from usdsprite.formats import colour
        try:
            colour.resolve(str(src["colorspace"]))
        except UsdSpriteError as exc:
            problems.append(f"{label}: source.colorspace: {exc}")
    for name in ("model", "detail"):
        if name in src:
            from usdsprite.track import TrackSettings
            try:
                TrackSettings(**{name: src[name]})
            except UsdSpriteError as exc:
                problems.append(f"{label}: source.{name}: {exc}")
    if "mirror" in src and not isinstance(src["mirror"], bool):
        problems.append(f"{label}: source.mirror: must be true or false, got {str(src['mirror'])[:40]!r}")
    from usdsprite.track.chunks import CHUNK_FRAMES, OVERLAP
    chunk, overlap = src.get("track_chunk", CHUNK_FRAMES), src.get("track_overlap", OVERLAP)
    if not (isinstance(chunk, int) and isinstance(overlap, int) and overlap >= 1 and chunk > 2 * overlap):
        problems.append(f"{label}: source.track_chunk must be a whole number of frames over twice "
                        f"source.track_overlap (a whole number, at least 1): got {chunk!r} and {overlap!r}")
    src = _paths(src, ("stage", "footage", "init", "matte"), base)
    _exist(src, ("stage", "init"), f"{label}: source", problems)
    if "keys" in src:  # [frame, file] pairs, the file relative to init's folder, else the manifest's
        home = Path(src["init"]).parent if "init" in src else base
        pairs = src["keys"] if isinstance(src["keys"], list) else None
        if pairs is None or not all(isinstance(k, list) and len(k) == 2 and isinstance(k[0], int)
                                    and isinstance(k[1], str) for k in pairs):
            problems.append(f"{label}: source.keys: give [frame, file] pairs, e.g. [[1040, \"k1040.json\"]]")
        else:
            src["keys"] = [[f, str(home / p)] for f, p in pairs]
    return src


def _target(raw: dict, label: str, base: Path, problems: list[str]) -> dict:
    tgt = _table(raw, "target", TARGET_KEYS, label, problems)
    if len(TARGET_KINDS & set(tgt)) != 1:
        problems.append(f"{label}: target needs exactly one of {', '.join(sorted(TARGET_KINDS))}")
    tgt = _paths(tgt, tuple(TARGET_KINDS) + ("joint_map",), base)
    _exist(tgt, tuple(TARGET_KINDS), f"{label}: target", problems)
    return tgt


def _exist(d: dict, keys, where: str, problems: list[str]) -> None:
    for k in keys:
        if k in d and not Path(d[k]).exists():
            problems.append(f"{where}.{k}: no such file {d[k]!r}")


def _steering(raw: dict, label: str, base: Path, problems: list[str]) -> tuple[str | None, dict | None]:
    """The shot's steering file and the match settings it holds (None, None without one)."""
    from usdsprite.steer.steering import read_steering
    given = raw.get("steering")
    if given is None:
        return None, None
    if not isinstance(given, str) or not given:
        problems.append(f"{label}: 'steering' must name a steering file")
        return None, None
    path = str(base / given) if not Path(given).is_absolute() else given
    if "match" in raw:
        problems.append(f"{label}: give 'steering' or a 'match' table, not both (the steering "
                        "file holds the match settings)")
    try:
        return path, read_steering(path).as_dict()
    except UsdSpriteError as exc:
        problems.append(f"{label}: steering: {exc}")
        return None, None


def _settings(raw: dict, defaults: dict, label: str, problems: list[str]) -> tuple[dict, dict]:
    """The shot's match and render settings (its own over the defaults), each checked by
    the settings class it becomes."""
    from usdsprite.match import MatchSettings
    from usdsprite.render import RenderSettings
    match = {**defaults.get("match", {}), **raw.get("match", {})}
    render = {**defaults.get("render", {}), **raw.get("render", {})}
    try:
        MatchSettings(**match)
    except Exception as exc:  # an unknown key (TypeError) or a settings error: say which shot
        problems.append(f"{label}: match: {exc}")
    keys = _render_keys()
    for k in sorted(set(render) - keys):
        problems.append(f"{label}: render: unknown key {k!r}")
    try:
        RenderSettings(**{k: v for k, v in render.items() if k in keys - {"chunk"}})
    except Exception as exc:
        problems.append(f"{label}: render: {exc}")
    if not isinstance(render.get("chunk", 50), int) or render.get("chunk", 50) < 1:
        problems.append(f"{label}: render.chunk must be a positive whole number")
    return match, render


def _output(raw: dict, label: str, base: Path, allow_outside: bool, outputs: dict,
            problems: list[str]) -> Path | None:
    """The shot's output folder, or None (said in ``problems``); ``outputs`` maps the folders
    taken so far to their shots."""
    output = raw.get("output")
    if not isinstance(output, str) or not output:
        problems.append(f"{label}: 'output' must name a folder")
        return None
    if ".." in Path(output).parts:
        problems.append(f"{label}: output {output!r} climbs out with '..'; name the folder plainly")
        return None
    where = (base / output).resolve()
    if not allow_outside and not where.is_relative_to(base):
        problems.append(f"{label}: output {output!r} lies outside the manifest's folder {str(base)!r} "
                        "(set [defaults] allow_outside = true to allow it)")
    if where in outputs:
        problems.append(f"{label}: output {output!r} is the same folder as shot "
                        f"{outputs[where]!r}'s; each shot needs its own")
    outputs.setdefault(where, raw["name"])
    return base / output


def load_manifest(path) -> list[Shot]:
    """Read and check a manifest; raises :class:`CheckFailed` listing every problem."""
    path = Path(path)
    doc = _read(path)
    base = path.resolve().parent
    problems: list[str] = []
    defaults = _defaults(doc, problems)
    allow_outside = defaults.get("allow_outside", False) is True
    shots_doc = doc.get("shot", [])
    if not isinstance(shots_doc, list) or not shots_doc:
        problems.append("no [[shot]] tables")
        shots_doc = []
    shots, names, outputs = [], set(), {}
    for i, raw in enumerate(shots_doc):
        label = f"shot {raw.get('name', i + 1)!r}" if isinstance(raw, dict) else f"shot {i + 1}"
        if not isinstance(raw, dict):
            problems.append(f"{label}: must be a table")
            continue
        for k in sorted(set(raw) - SHOT_KEYS):
            problems.append(f"{label}: unknown key {k!r}")
        name = raw.get("name")
        if not isinstance(name, str) or not name or "/" in name:
            problems.append(f"{label}: 'name' must be a plain non-empty string")
            continue
        if name in names:
            problems.append(f"{label}: the name is used twice")
        names.add(name)
        src = _sources(raw, label, base, problems)
        tgt = _target(raw, label, base, problems)
        match, render = _settings(raw, defaults, label, problems)
        steering, steered = _steering(raw, label, base, problems)
        output = _output(raw, label, base, allow_outside, outputs, problems)
        if output is not None:
            shots.append(Shot(name, src, tgt, output, steered if steered is not None else match,
                              render, bool(raw.get("report", True)), steering))
    if problems:
        raise CheckFailed(problems, path=path)
    return shots
