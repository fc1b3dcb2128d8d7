"""BVH motion capture reader: hierarchy, channels and forward kinematics.

Why not pybvh or bvhio: usdsprite needs world-space joint positions for every
frame as one numpy array, errors that name the line, and all of the traps in
the shared mocap (a tab after ``Frame Time:``, ``CHANNELS`` lines without
indentation, position channels on non-root joints, rotation order changing
from joint to joint). bvhio builds a Python object per joint and frame
(slow for 10^5 frames) and gives no line numbers; a whitespace-token parser
with vectorised forward kinematics is short and handles every trap.

Conventions (the common reading of the format, as Blender's importer does):
rotation channels compose in the order listed (``Zrotation Xrotation
Yrotation`` means ``Rz @ Rx @ Ry``); position channels replace the matching
OFFSET component; End Sites become extra joints named ``<parent>.end``.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from usdsprite.core import budget
from usdsprite.core.motion3d import Motion3D, snap_rate
from usdsprite.errors import InputError

_AXES = {"X": 0, "Y": 1, "Z": 2}


class _Tokens:
    def __init__(self, text: str, path: Path):
        self.items = [(tok, n) for n, line in enumerate(text.splitlines(), 1) for tok in line.split()]
        self.i = 0
        self.path = path

    def error(self, message: str, line: int | None = None) -> InputError:
        if line is None:
            line = self.items[min(self.i, len(self.items) - 1)][1] if self.items else 1
        return InputError(message, path=self.path, where=f"line {line}")

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.items):
            raise self.error(f"file ends where {what} was expected (truncated?)")
        self.i += 1
        return self.items[self.i - 1]

    def expect(self, word: str) -> None:
        tok, line = self.next(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, found {tok!r}", line)

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"expected a number for {what}, found {tok!r}", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what} is {tok}", line)
        return value


def _parse_joint(tok: _Tokens, name: str, parent: int, joints: list) -> None:
    """The joint ``name`` and everything under it, into ``joints`` (parents first).

    With a stack of open joints rather than recursion: a chain thousands of joints deep is
    read like any other (recursion ran out of Python's stack at about a thousand)."""
    stack = [_open_joint(tok, name, parent, joints)]
    while stack:
        index = stack[-1]
        joint = joints[index]
        word, line = tok.next("OFFSET, CHANNELS, JOINT, End Site or '}'")
        key = word.upper()
        if key == "OFFSET":
            joint["offset"] = [tok.number("OFFSET") for _ in range(3)]
        elif key == "CHANNELS":
            count = tok.number("channel count")
            if count != int(count) or not 0 <= count <= 6:
                raise tok.error(f"bad channel count {count:g}", line)
            for _ in range(int(count)):
                ch, cline = tok.next("channel name")
                if len(ch) != 9 or ch[0].upper() not in _AXES or ch[1:].lower() not in ("position", "rotation"):
                    raise tok.error(f"unknown channel {ch!r}", cline)
                joint["channels"].append((ch[1:].lower(), _AXES[ch[0].upper()]))
        elif key == "JOINT":
            child, _ = tok.next("joint name")
            stack.append(_open_joint(tok, child, index, joints))
        elif key == "END":
            tok.expect("Site")
            end = {"name": f"{joint['name']}.end", "parent": index, "offset": None, "channels": []}
            tok.expect("{")
            tok.expect("OFFSET")
            end["offset"] = [tok.number("OFFSET") for _ in range(3)]
            tok.expect("}")
            joints.append(end)
        elif key == "}":
            if joint["offset"] is None:
                raise tok.error(f"joint {joint['name']!r} has no OFFSET")
            stack.pop()
        else:
            raise tok.error(f"unexpected {word!r} in joint {joint['name']!r}", line)


def _open_joint(tok: _Tokens, name: str, parent: int, joints: list) -> int:
    joints.append({"name": name, "parent": parent, "offset": None, "channels": []})
    tok.expect("{")
    return len(joints) - 1


def _rotation(axis: int, degrees: np.ndarray) -> np.ndarray:
    r = np.radians(degrees)
    c, s = np.cos(r), np.sin(r)
    m = np.zeros((len(r), 3, 3))
    a, b = [(1, 2), (2, 0), (0, 1)][axis]
    m[:, axis, axis] = 1.0
    m[:, a, a] = c
    m[:, b, b] = c
    m[:, a, b] = -s
    m[:, b, a] = s
    return m


def memory_estimate(frames: int, channels: int, joints: int) -> int:
    """Bytes reading a BVH allocates: the channels, the positions, and their copies on the
    way to 2D skeletons (resampling, projection), float64."""
    return 8 * frames * (channels + 3 * 3 * joints)


def read_bvh(path, max_memory: str | None = None) -> Motion3D:
    """Read a BVH file into world-space joint positions (Y up, the BVH convention); refuse
    one whose frames would need more memory than ``max_memory`` (default: what is available)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from exc
    found = re.search(r"^[ \t]*MOTION[ \t]*\r?$", text, re.MULTILINE)
    if not found:
        raise InputError("no MOTION section (not a BVH file, or truncated)", path=path)
    head = text[:found.start()]
    tok = _Tokens(head, path)
    tok.expect("HIERARCHY")
    word, line = tok.next("ROOT")
    if word.upper() != "ROOT":
        raise tok.error(f"expected 'ROOT', found {word!r}", line)
    root, _ = tok.next("root name")
    joints: list[dict] = []
    _parse_joint(tok, root, -1, joints)
    if tok.i != len(tok.items):
        raise tok.error("only one ROOT hierarchy is supported")

    header_lines = head.count("\n") + 1  # the MOTION line
    # the lines after MOTION up to 'Frame Time:' (the frames after them are not split up)
    lines = text[found.end():found.end() + 4096].split("\n")[1:7]
    frames = frame_time = None
    body_start = None
    for k, ln in enumerate(lines[:6]):
        key, _, value = ln.partition(":")
        key = key.strip().lower()
        try:
            if key == "frames":
                frames = int(value.strip())
            elif key == "frame time":
                frame_time = float(value.strip())
                body_start = k + 1
                break
        except ValueError:
            raise InputError(f"bad {key!r} value {value.strip()!r}", path=path,
                             where=f"line {header_lines + k + 1}") from None
    if frames is None or frame_time is None:
        raise InputError("MOTION section lacks 'Frames:' or 'Frame Time:'", path=path,
                         where=f"line {header_lines + 1}")
    if frames <= 0:
        raise InputError(f"the file declares {frames} frames", path=path)
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"frame time {frame_time} is not positive", path=path)
    if not 1e-4 <= frame_time <= 10.0:  # 10,000 to 0.1 frames a second: anything else is a typo
        raise InputError(f"frame time {frame_time:g} s ({1 / frame_time:g} frames a second) is not "
                         "a motion-capture rate; expected 0.0001-10 s", path=path,
                         where=f"line {header_lines + body_start}")

    n_ch = sum(len(j["channels"]) for j in joints)
    first_line = header_lines + body_start + 1
    budget.require(memory_estimate(frames, n_ch, len(joints)) + len(text),
                   f"reading {frames:,} BVH frames of {len(joints)} joints",
                   "import part of it (--range FIRST-LAST), or give more memory (--max-memory)",
                   max_memory, path=path)
    # the numbers straight from the text, one C pass, no list of lines or of words
    offset = found.end() + 1 + sum(len(ln) + 1 for ln in lines[:body_start])  # the first frame
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # older numpy: "not read to its end"
        try:
            values = np.fromstring(text[offset:], dtype=np.float64, sep=" ")
        except ValueError:  # not numeric somewhere: the line-by-line pass below says where
            values = np.empty(0)
    if values.size != frames * n_ch:  # short, not numeric, or lines of other lengths: say where
        body = [ln for ln in text[offset:].split("\n") if ln.strip()]
        if len(body) < frames:
            raise InputError(f"{frames} frames declared, {len(body)} found (truncated?)", path=path,
                             where=f"line {first_line + len(body)}")
        for k, ln in enumerate(body[:frames]):
            try:
                row = np.array(ln.split(), dtype=np.float64)
            except ValueError:
                raise InputError("motion data is not numeric", path=path,
                                 where=f"line {first_line + k}") from None
            if len(row) != n_ch:
                raise InputError(f"{len(row)} values on a frame line, the hierarchy has "
                                 f"{n_ch} channels", path=path, where=f"line {first_line + k}")
        if values.size < frames * n_ch:
            raise InputError("motion data does not read as numbers", path=path)
        values = values[:frames * n_ch]  # every declared frame is right; more lines follow
    data = values.reshape(frames, n_ch)
    bad = ~np.isfinite(data)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise InputError("motion data holds NaN or infinite values", path=path,
                         where=f"line {first_line + k}")
    return Motion3D(tuple(j["name"] for j in joints), np.array([j["parent"] for j in joints]),
                    _forward_kinematics(joints, data), snap_rate(1.0 / frame_time), "Y")


def _forward_kinematics(joints: list[dict], data: np.ndarray, block: int = 20000) -> np.ndarray:
    """World positions, a block of frames at a time (the rotations of every joint for all
    frames at once would be 72 bytes per joint-frame)."""
    n_f = data.shape[0]
    pos = np.zeros((n_f, len(joints), 3))
    for a in range(0, n_f, block):
        pos[a:a + block] = _fk_block(joints, data[a:a + block])
    return pos


def _fk_block(joints: list[dict], data: np.ndarray) -> np.ndarray:
    n_f = data.shape[0]
    pos = np.zeros((n_f, len(joints), 3))
    rot = np.zeros((len(joints), n_f, 3, 3))
    col = 0
    for j, joint in enumerate(joints):
        local_t = np.tile(np.asarray(joint["offset"], dtype=np.float64), (n_f, 1))
        local_r = np.broadcast_to(np.eye(3), (n_f, 3, 3))
        for kind, axis in joint["channels"]:
            if kind == "position":
                local_t[:, axis] = data[:, col]
            else:
                local_r = local_r @ _rotation(axis, data[:, col])
            col += 1
        p = joint["parent"]
        if p < 0:
            pos[:, j] = local_t
            rot[j] = local_r
        else:
            pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", rot[p], local_t)
            rot[j] = rot[p] @ local_r
    return pos
