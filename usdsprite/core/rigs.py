"""Mapping the joints of a 3D rig (BVH, UsdSkel) onto a 2D skeleton's joints.

The 15 joints follow OpenPose's definitions, which is what detections of real
footage give: the neck is midway between the shoulders and the pelvis midway
between the hips (OpenPose's MidHip), not a rig's root or spine joint. Rigs
put their own joints elsewhere (a CMU root sits above the hip joints), and
matching a rig against footage compares angles between limbs, so the maps
rebuild those two joints from the shoulders and hips.

A joint map names, for every target joint (by default the 15 human joints),
one rig joint or a list of rig joints whose mean position it takes (handy
for a rig without a neck: ``"neck": ["LeftArm", "RightArm"]``). Maps for the
rigs usdsprite knows live in ``usdsprite/rigs/*.json`` and are picked
automatically; any other rig needs a map file of the same form::

    {"description": "...", "joints": {"head": "Head", "neck": ["LArm", "RArm"], ...}}
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usdsprite.core.motion3d import Motion3D
from usdsprite.core.skeleton import DETAIL, HUMAN15, LEVELS, Topology, human_topology
from usdsprite.errors import InputError

BUILTIN_DIR = Path(__file__).resolve().parent.parent / "rigs"


@dataclass(frozen=True)
class JointMap:
    """Target joint name -> rig joint names whose mean position it takes."""

    name: str
    joints: dict
    #: a detail joint (toe, heel, index, thumb) the map names and the rig lacks is refused;
    #: the built-in maps, each for several rigs, leave it missing instead
    strict: bool = True

    def resolve(self, rig_names, topology: Topology = HUMAN15) -> list[list[int]]:
        """Rig joint indices for each target joint, in ``topology`` order (none for a detail
        joint the map does not name: it is missing, never guessed).

        Rig names match by full name or, for UsdSkel paths, by the last path
        element when that is unique. Raises :class:`InputError` listing every
        joint that cannot be found.
        """
        rig_names = [str(n) for n in rig_names]
        leaf = {}
        for i, n in enumerate(rig_names):
            leaf.setdefault(n.rsplit("/", 1)[-1], []).append(i)
        exact = {n: i for i, n in enumerate(rig_names)}
        out, problems = [], []
        for target in topology.names:
            sources = self.joints.get(target)
            detail = target in DETAIL_JOINTS
            if sources is None:
                if not detail:
                    problems.append(f"{target} (not in the map)")
                out.append([])
                continue
            idx = []
            for s in sources:
                if s in exact:
                    idx.append(exact[s])
                elif len(leaf.get(s, ())) == 1:
                    idx.append(leaf[s][0])
                elif s in leaf:
                    problems.append(f"{target} -> {s} (ambiguous, give the full path)")
                elif not detail or self.strict:
                    problems.append(f"{target} -> {s}" + (" (a detail joint the rig lacks)" if detail else ""))
                else:
                    idx = []
                    break
            out.append(idx)
        if problems:
            raise InputError(f"joint map {self.name!r} does not fit this rig; missing: "
                             + ", ".join(problems))
        return out

    def fits(self, rig_names, topology: Topology = HUMAN15) -> bool:
        try:
            self.resolve(rig_names, topology)
        except InputError:
            return False
        return True


DETAIL_JOINTS = frozenset(j for part in DETAIL.values() for j, _ in part)


def level_for(jmap: JointMap, rig_names) -> str:
    """The most detailed level ``jmap`` gives of a rig: the parts of which it finds at least
    one joint (the rest of a part is missing)."""
    topo = human_topology("body+feet+hands")
    found = {name for name, idx in zip(topo.names, jmap.resolve(rig_names, topo))
             if idx and name in DETAIL_JOINTS}
    best = "body"
    for level, parts in LEVELS.items():
        if parts and any(j in found for j, _ in DETAIL[parts[-1]]):
            best = level
    return best


def joint_map_from_dict(data, name: str) -> JointMap:
    """Validate a joint-map document (``{"joints": {...}}`` or the bare mapping)."""
    if not isinstance(data, dict):
        raise InputError("a joint map must be a JSON object", path=name)
    joints = data.get("joints", data)
    if not isinstance(joints, dict):
        raise InputError("'joints' must map joint names to rig joint names", path=name)
    clean = {}
    for target, source in joints.items():
        if target == "description":
            continue
        sources = [source] if isinstance(source, str) else source
        if not (isinstance(sources, list) and sources and all(isinstance(s, str) and s for s in sources)):
            raise InputError(f"joint {target!r} must map to a rig joint name or a list of them",
                             path=name)
        clean[str(target)] = tuple(sources)
    return JointMap(str(data.get("description", Path(name).stem)), clean)


def load_joint_map(path) -> JointMap:
    """Read a joint-map JSON file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read joint map: {exc.strerror}", path=path) from exc
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"joint map is not valid JSON: {str(exc)[:100]}", path=path) from None
    return joint_map_from_dict(data, str(path))


def builtin_joint_maps() -> list[JointMap]:
    import dataclasses
    return [dataclasses.replace(load_joint_map(p), strict=False) for p in sorted(BUILTIN_DIR.glob("*.json"))]


def detect_joint_map(rig_names, topology: Topology = HUMAN15, source: str | None = None) -> JointMap:
    """The built-in map that fits ``rig_names``; :class:`InputError` if none does."""
    for jmap in builtin_joint_maps():
        if jmap.fits(rig_names, topology):
            return jmap
    sample = ", ".join(str(n).rsplit("/", 1)[-1] for n in list(rig_names)[:8])
    raise InputError(f"unknown rig (joints {sample}, ...): give a joint map with --joint-map "
                     f"(see {BUILTIN_DIR} for examples)", path=source)


def mapped_positions(motion: Motion3D, jmap: JointMap, topology: Topology = HUMAN15) -> np.ndarray:
    """``float64 (F, J, 3)``: the motion's positions at ``topology``'s joints."""
    index = jmap.resolve(motion.names, topology)
    nothing = np.full(motion.positions.shape[:1] + (3,), np.nan)
    return np.stack([motion.positions[:, idx].mean(axis=1) if idx else nothing for idx in index], axis=1)


def joints15(motion: Motion3D, jmap: JointMap | None = None, topology: Topology = HUMAN15) -> np.ndarray:
    """``(F, J, 3)`` world positions of ``topology``'s joints (the 15 by default), Y up,
    facing the camera (NaN where the rig has no such detail joint)."""
    jmap = jmap or detect_joint_map(motion.names)
    pts = mapped_positions(motion, jmap, topology)
    if motion.up_axis == "Z":
        pts = np.stack([pts[..., 0], pts[..., 2], -pts[..., 1]], axis=-1)
    return facing_front(pts)


def heading(pts: np.ndarray) -> np.ndarray:  # the hips: the first 15 joints of every level
    """``(F,)`` radians: where the performer faces, about the vertical (0 = +Z)."""
    hips = pts[:, HUMAN15.index("l_hip")] - pts[:, HUMAN15.index("r_hip")]
    return np.arctan2(-hips[:, 2], hips[:, 0])  # facing is perpendicular to the hips


def turned_about_vertical(pts: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Each frame of ``(F, J, 3)`` Y-up positions turned by ``-angle[f]`` radians about the
    vertical through its joints' centre."""
    c, s = np.cos(-angle)[:, None], np.sin(-angle)[:, None]
    centre = np.nanmean(pts, axis=1, keepdims=True)  # a detail joint the rig lacks is NaN
    d = pts - centre
    out = d.copy()
    out[..., 0] = c * d[..., 0] + s * d[..., 2]
    out[..., 2] = -s * d[..., 0] + c * d[..., 2]
    return out + centre


def facing_front(pts: np.ndarray) -> np.ndarray:
    """Turn a clip about the vertical so its performer first faces the camera (+Z)."""
    return turned_about_vertical(pts, np.full(len(pts), heading(pts[:1])[0]))
