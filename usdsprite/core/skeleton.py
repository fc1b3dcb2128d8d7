"""Skeleton topology and 2D skeleton sequences (pure numpy, no pxr).

A topology is declared the way UsdSkel declares it: an ordered list of joint
paths, where a joint's parent is its nearest ancestor path in the list and
parents come before their children (see OpenUSD's ``UsdSkelTopology``). So the
in-memory hierarchy and the one in a ``.usda`` file cannot disagree.

The default human skeleton has 15 joints in the order of OpenPose BODY_25
keypoints 0-14 and 14 limbs; rooting the tree at the head keeps both that
order and the parents-first rule. Its levels of detail add heels and toes below
the ankles and index and thumb below the wrists (:data:`LEVELS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from usdsprite.errors import InputError, TopologyError

#: Joint names of the default human skeleton, in OpenPose BODY_25 order 0-14.
HUMAN_JOINTS = (
    "head", "neck",
    "r_shoulder", "r_elbow", "r_wrist",
    "l_shoulder", "l_elbow", "l_wrist",
    "pelvis",
    "r_hip", "r_knee", "r_ankle",
    "l_hip", "l_knee", "l_ankle",
)
_HUMAN_PARENTS = (-1, 0, 1, 2, 3, 1, 5, 6, 1, 8, 9, 10, 8, 12, 13)

#: Largest coordinate magnitude accepted, in pixels. Positions are stored
#: quantised to 1/256 px; float32 holds those, and differences of two, exactly
#: up to 2**16.
MAX_COORDINATE = 32768.0
#: Largest frame number magnitude (what USD's integer arrays and EXR headers hold).
MAX_FRAME = 2**31 - 1
#: Confidence ``track`` gives a joint-frame it flagged (lost, or its flow check failed).
FLAGGED_CONFIDENCE = 0.1


@dataclass(frozen=True)
class Topology:
    """A tree of named joints declared by UsdSkel-style joint paths.

    Parameters
    ----------
    paths : tuple of str
        Joint paths such as ``"head/neck/r_shoulder"``; a joint's parent is
        the nearest ancestor path in the list, and must come before it.
    """

    paths: tuple[str, ...]
    parents: np.ndarray = field(init=False, repr=False, compare=False)
    names: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        paths = tuple(str(p) for p in self.paths)
        object.__setattr__(self, "paths", paths)
        if not paths:
            raise TopologyError("topology has no joints")
        index = {}
        for i, p in enumerate(paths):
            if not p or p.startswith("/") or p.endswith("/") or "//" in p:
                raise TopologyError(f"joint path {p!r} is not a relative path like 'hips/spine'")
            if p in index:
                raise TopologyError(f"joint path {p!r} appears twice")
            index[p] = i
        parents = np.full(len(paths), -1, dtype=np.int64)
        for i, p in enumerate(paths):
            parts = p.split("/")
            for k in range(len(parts) - 1, 0, -1):
                anc = "/".join(parts[:k])
                if anc in index:
                    if index[anc] > i:
                        raise TopologyError(
                            f"joint {p!r} comes before its parent {anc!r}; parents must come first"
                        )
                    parents[i] = index[anc]
                    break
        roots = np.flatnonzero(parents < 0)
        if len(roots) != 1:
            names = ", ".join(paths[r] for r in roots)
            raise TopologyError(f"topology must be one tree, found {len(roots)} roots: {names}")
        parents.setflags(write=False)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "names", tuple(p.rsplit("/", 1)[-1] for p in paths))

    @classmethod
    def from_parents(cls, names, parents) -> "Topology":
        """Build a topology from joint names and parent indices (-1 for the root).

        Parents must come before their children, as in UsdSkel.
        """
        names = [str(n) for n in names]
        parents = [int(p) for p in parents]
        if len(names) != len(parents):
            raise TopologyError(f"{len(names)} joint names but {len(parents)} parents")
        paths: list[str] = []
        for i, (name, p) in enumerate(zip(names, parents)):
            if not -1 <= p < i:
                raise TopologyError(
                    f"joint {name!r} has parent index {p}; parents must come first")
            paths.append(name if p < 0 else f"{paths[p]}/{name}")
        return cls(tuple(paths))

    @property
    def n_joints(self) -> int:
        return len(self.paths)

    @property
    def limbs(self) -> np.ndarray:
        """``int64 (J-1, 2)``: (parent, child) joint indices of every limb."""
        child = np.flatnonzero(self.parents >= 0)
        return np.stack([self.parents[child], child], axis=1)

    def index(self, name: str) -> int:
        """Index of a joint given by full path or by unique leaf name."""
        if name in self.paths:
            return self.paths.index(name)
        hits = [i for i, n in enumerate(self.names) if n == name]
        if len(hits) == 1:
            return hits[0]
        if hits:
            raise TopologyError(f"joint name {name!r} is ambiguous; give its full path")
        raise TopologyError(f"unknown joint {name!r}; joints are: {', '.join(self.names)}")

    def is_human15(self) -> bool:
        return self == HUMAN15


HUMAN15 = Topology.from_parents(HUMAN_JOINTS, _HUMAN_PARENTS)

#: The detail below the 15 joints, by part: (joint, its parent). A level's topology is the 15
#: joints in their order, then its parts' joints as children of the ankles and wrists, so a
#: stage with more detail is still a stage of the 15-joint skeleton to a reader that knows
#: only those (it finds every one of them at its path).
DETAIL = {
    "feet": (("r_heel", "r_ankle"), ("r_toe", "r_ankle"), ("l_heel", "l_ankle"), ("l_toe", "l_ankle")),
    "hands": (("r_index", "r_wrist"), ("r_thumb", "r_wrist"), ("l_index", "l_wrist"), ("l_thumb", "l_wrist")),
}
#: The named levels of detail, each with the parts it adds.
LEVELS = {"body": (), "body+feet": ("feet",), "body+feet+hands": ("feet", "hands")}


def human_topology(level: str = "body") -> Topology:
    """The human skeleton at ``level`` (one of :data:`LEVELS`)."""
    if level not in LEVELS:
        raise InputError(f"unknown skeleton level {level!r} (levels: {', '.join(LEVELS)})")
    names, parents = list(HUMAN_JOINTS), list(_HUMAN_PARENTS)
    for part in LEVELS[level]:
        for joint, parent in DETAIL[part]:
            names.append(joint)
            parents.append(HUMAN_JOINTS.index(parent))
    return Topology.from_parents(names, parents)


HUMAN_FEET = human_topology("body+feet")
HUMAN_FULL = human_topology("body+feet+hands")
_DETAIL_PARENT = {j: p for part in DETAIL.values() for j, p in part}


def level_of(topology: Topology) -> str:
    """The level ``topology`` is (``"body"``, ``"body+feet"``, ``"body+feet+hands"``), or
    ``""`` for a skeleton that is none of them (a rig's own)."""
    for level in LEVELS:
        if topology == human_topology(level):
            return level
    return ""


def shared_level(a: Topology, b: Topology) -> str:
    """The most detailed level both skeletons are at or above (``""`` if either is no level)."""
    la, lb = level_of(a), level_of(b)
    if not la or not lb:
        return ""
    order = list(LEVELS)
    return order[min(order.index(la), order.index(lb))]


def check_detail(topology: Topology) -> None:
    """:class:`TopologyError` naming a detail joint (``l_toe``, ``r_thumb`` ...) that is not
    below its parent joint: a stage like that is no stage of a level."""
    names = topology.names
    for i, name in enumerate(names):
        want = _DETAIL_PARENT.get(name)
        if want is None:
            continue
        p = int(topology.parents[i])
        if p < 0 or names[p] != want:
            raise TopologyError(f"detail joint {name!r} is below {names[p] if p >= 0 else 'nothing'!r}, "
                                f"not {want!r}: a skeleton's {name} hangs from its {want}")


def _as_array(name, value, dtype, shape):
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.shape != shape:
        raise InputError(f"{name} has shape {arr.shape}, expected {shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class SkeletonSequence:
    """A sequence of 2D skeletons in image pixels (x right, y down).

    Attributes
    ----------
    topology : Topology
        The joint tree, ``J`` joints.
    frames : int64 (F,)
        Frame numbers, strictly increasing (gaps allowed).
    positions : float64 (F, J, 2)
        Joint positions in pixels; NaN where a joint is missing (unknown).
    confidence : float32 (F, J)
        Per-joint confidence in [0, 1]; 0 where missing.
    visible : bool (F, J)
        False where a joint is occluded (position estimated) or missing.
    fps : float
        Frames per second of the sequence's time codes.
    image_size : (int, int)
        Width and height of the image the positions refer to, pixels.
    origin : str
        What the skeletons were made from (importer and input), for provenance.
    """

    topology: Topology
    frames: np.ndarray
    positions: np.ndarray
    confidence: np.ndarray
    visible: np.ndarray
    fps: float
    image_size: tuple[int, int]
    origin: str = ""

    def __post_init__(self):
        frames = np.asarray(self.frames)
        if frames.ndim != 1:
            raise InputError(f"frames must be one-dimensional, got shape {frames.shape}")
        if frames.size and not np.all(np.isfinite(frames.astype(np.float64))):
            raise InputError("frame numbers must be finite")
        if frames.size and np.any(frames != np.round(frames)):
            raise InputError("frame numbers must be whole numbers")
        if frames.size and np.any(np.abs(frames.astype(np.float64)) > MAX_FRAME):
            f = frames[np.argmax(np.abs(frames.astype(np.float64)))]
            raise InputError(f"frame number {f:.0f} is out of range: frame numbers must lie within "
                             f"+-{MAX_FRAME:,} (what USD's integer arrays and EXR headers hold)")
        frames = _as_array("frames", frames, np.int64, frames.shape)
        n_f, n_j = len(frames), self.topology.n_joints
        if n_f == 0:
            raise InputError("the sequence has no frames")
        bad = np.flatnonzero(np.diff(frames) <= 0)
        if bad.size:
            raise InputError(
                f"frame numbers must increase: frame {frames[bad[0] + 1]} follows {frames[bad[0]]}")
        pos = _as_array("positions", self.positions, np.float64, (n_f, n_j, 2))
        conf = _as_array("confidence", self.confidence, np.float32, (n_f, n_j))
        vis = _as_array("visible", self.visible, bool, (n_f, n_j))
        # (a NaN is a missing joint: neither infinite nor too far)
        infinite = np.isinf(pos)
        big = (pos > MAX_COORDINATE) | (pos < -MAX_COORDINATE)
        for mask, what in ((infinite, "is infinite"), (big, f"exceeds {MAX_COORDINATE:g} px")):
            if mask.any():
                f, j, _ = np.argwhere(mask)[0]
                raise InputError(
                    f"position of joint {self.topology.names[j]!r} {what} at frame {frames[f]}")
        if np.any(np.isnan(conf)) or np.any((conf < 0) | (conf > 1)):
            f, j = np.argwhere(~((conf >= 0) & (conf <= 1)))[0]
            raise InputError(
                f"confidence of joint {self.topology.names[j]!r} is {conf[f, j]} at frame "
                f"{frames[f]}; it must lie in [0, 1]")
        # A missing joint has no position: both coordinates NaN, invisible, confidence 0.
        missing = np.isnan(pos).any(axis=2)
        if missing.any():
            pos = pos.copy()
            pos[missing] = np.nan
            conf = conf.copy()
            conf[missing] = 0.0
            vis = vis.copy()
            vis[missing] = False
            for a in (pos, conf, vis):
                a.setflags(write=False)
        w, h = (int(v) for v in self.image_size)
        if w <= 0 or h <= 0:
            raise InputError(f"image size must be positive, got {w}x{h}")
        fps = float(self.fps)
        if not np.isfinite(fps) or fps <= 0:
            raise InputError(f"frame rate must be a positive number, got {self.fps}")
        for name, value in (("frames", frames), ("positions", pos), ("confidence", conf),
                            ("visible", vis), ("fps", fps), ("image_size", (w, h))):
            object.__setattr__(self, name, value)

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    @property
    def n_joints(self) -> int:
        return self.topology.n_joints

    @property
    def missing(self) -> np.ndarray:
        """``bool (F, J)``: joints with no position at all."""
        return np.isnan(self.positions[..., 0])

    @property
    def flagged(self) -> np.ndarray:
        """``bool (F, J)``: joint-frames ``track`` flagged (lost, or failed its flow check)."""
        return (self.confidence <= FLAGGED_CONFIDENCE + 1e-6) & self.visible

    def take(self, indices) -> "SkeletonSequence":
        """The frames at the given positions (not frame numbers), in that order."""
        idx = np.asarray(indices, dtype=np.int64)
        return SkeletonSequence(
            self.topology, self.frames[idx], self.positions[idx], self.confidence[idx],
            self.visible[idx], self.fps, self.image_size, self.origin)

    def on(self, topology: Topology) -> "SkeletonSequence":
        """The same frames on ``topology``, whose joints this one has (by name): a level of
        detail's sequence seen at a lower level."""
        if topology == self.topology:
            return self
        idx = [self.topology.index(n) for n in topology.names]
        return SkeletonSequence(topology, self.frames, self.positions[:, idx], self.confidence[:, idx],
                                self.visible[:, idx], self.fps, self.image_size, self.origin)

    def renumbered(self, first_frame: int) -> "SkeletonSequence":
        """The same skeletons with frame numbers shifted to start at ``first_frame``."""
        frames = self.frames - self.frames[0] + int(first_frame)
        return SkeletonSequence(
            self.topology, frames, self.positions, self.confidence, self.visible,
            self.fps, self.image_size, self.origin)

    def frame_gaps(self) -> list[tuple[int, int]]:
        """Inclusive ranges of frame numbers missing between first and last frame."""
        d = np.flatnonzero(np.diff(self.frames) > 1)
        return [(int(self.frames[i] + 1), int(self.frames[i + 1] - 1)) for i in d]

    def empty_ranges(self) -> list[tuple[int, int]]:
        """Inclusive frame-number ranges of consecutive frames in which no joint is known
        (no person: a detector that found nobody, or a person not followed there)."""
        return ranges_of(self.frames[self.missing.all(axis=1)])

    def empty_summary(self) -> str:
        """One line: how many frames have no person, and the longest such stretch."""
        gaps = self.empty_ranges()
        if not gaps:
            return f"every one of the {self.n_frames} frames has a person"
        n = int(self.missing.all(axis=1).sum())
        a, b = max(gaps, key=lambda g: (g[1] - g[0], -g[0]))
        return (f"{n} of {self.n_frames} frames have no person ({100 * n / self.n_frames:.1f} %), "
                f"longest gap {b - a + 1} frames ({a}-{b})")


def ranges_of(frames) -> list[tuple[int, int]]:
    """Inclusive runs of consecutive numbers in sorted ``frames``: ``[3, 4, 5, 9]`` -> ``[(3, 5), (9, 9)]``."""
    frames = np.asarray(frames, dtype=np.int64)
    if not len(frames):
        return []
    breaks = np.flatnonzero(np.diff(frames) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(frames) - 1]])
    return [(int(frames[a]), int(frames[b])) for a, b in zip(starts, ends)]


def format_ranges(ranges, most: int = 8) -> str:
    """``"1001-1003, 1010"``, the first ``most`` ranges, then how many more."""
    parts = [f"{a}-{b}" if b > a else f"{a}" for a, b in ranges[:most]]
    if len(ranges) > most:
        parts.append(f"and {len(ranges) - most} more")
    return ", ".join(parts)
