"""Matching cases with known answers, built from real motion capture, and their scores.

A case has a source made of several clips and a target made of segments of
those clips played at another speed, by another body (limb lengths changed),
through another camera (scale, shift, a few degrees of turn and roll) with
pixel noise, so the true source frame of every target frame is known. An
*unseen* case has a target whose motion the source never saw; there only the
pose distance and the smoothness can be scored.

Used by the quality tests and by ``benchmarks/match_quality.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from usdsprite.core.motion3d import Motion3D
from usdsprite.core.projection import OrbitCamera, project_orbit
from usdsprite.core.rigs import JointMap, detect_joint_map, mapped_positions
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
from usdsprite.match.features import pose_features
from usdsprite.match.settings import MatchSettings
from usdsprite.match.stats import HOLD, JUMP, classify_moves, remap_stats

FPS = 30.0
CLIP_GAP = 100  # frame numbers left free between source clips


def joints15(motion: Motion3D, jmap: JointMap | None = None) -> np.ndarray:
    """``(F, 15, 3)`` world positions of the 15 joints, Y up."""
    jmap = jmap or detect_joint_map(motion.names)
    pts = mapped_positions(motion, jmap)
    if motion.up_axis == "Z":
        pts = np.stack([pts[..., 0], pts[..., 2], -pts[..., 1]], axis=-1)
    return facing_front(pts)


def _heading(pts: np.ndarray) -> np.ndarray:
    """``(F,)`` radians: where the performer faces, about the vertical (0 = +Z)."""
    hips = pts[:, HUMAN15.index("l_hip")] - pts[:, HUMAN15.index("r_hip")]
    return np.arctan2(-hips[:, 2], hips[:, 0])  # facing is perpendicular to the hips


def _turn(pts: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(-angle)[:, None], np.sin(-angle)[:, None]
    centre = pts.mean(axis=1, keepdims=True)
    d = pts - centre
    out = d.copy()
    out[..., 0] = c * d[..., 0] + s * d[..., 2]
    out[..., 2] = -s * d[..., 0] + c * d[..., 2]
    return out + centre


def facing_front(pts: np.ndarray) -> np.ndarray:
    """Turn a clip about the vertical so its performer first faces the camera (+Z)."""
    return _turn(pts, np.full(len(pts), _heading(pts[:1])[0]))


def following_view(pts: np.ndarray, seconds: float = 1.0) -> np.ndarray:
    """The clip seen by a camera that keeps facing the performer (heading smoothed)."""
    h = np.unwrap(_heading(pts))
    k = max(1, int(seconds * FPS))
    kernel = np.ones(k) / k
    smooth = np.convolve(np.pad(h, (k // 2, k - 1 - k // 2), mode="edge"), kernel, mode="valid")
    return _turn(pts, smooth)


def sample(pts: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Positions at ``times`` (seconds), linearly interpolated."""
    f = np.clip(times * fps, 0, len(pts) - 1)
    i0 = np.floor(f).astype(int)
    i1 = np.minimum(i0 + 1, len(pts) - 1)
    w = (f - i0)[:, None, None]
    return pts[i0] * (1 - w) + pts[i1] * w


def other_body(pts: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Change every limb's length by ``scales[j]`` (per child joint), keeping the angles."""
    out = pts.copy()
    for j, p in enumerate(HUMAN15.parents):
        if p >= 0:
            out[:, j] = out[:, p] + (pts[:, j] - pts[:, p]) * scales[j]
    return out


def project(pts: np.ndarray, camera: OrbitCamera, roll_deg: float = 0.0, scale: float = 1.0,
            shift=(0.0, 0.0), noise_px: float = 0.0, rng=None) -> np.ndarray:
    px = project_orbit(pts, camera)
    if roll_deg or scale != 1.0 or any(shift):
        w, h = camera.image_size
        c = np.array([w / 2, h / 2])
        a = np.radians(roll_deg)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        px = (px - c) @ rot.T * scale + c + np.asarray(shift)
    if noise_px:
        px = px + (rng or np.random.default_rng(0)).normal(0, noise_px, px.shape)
    return px


def sequence(px: np.ndarray, frames, image_size=(1280, 720), origin="case") -> SkeletonSequence:
    n = len(px)
    return SkeletonSequence(HUMAN15, np.asarray(frames), px, np.ones((n, 15)), np.ones((n, 15), bool),
                            FPS, image_size, origin)


@dataclass
class Case:
    """A source, a target and (for retimed cases) the true source frame of each target frame."""

    name: str
    source: SkeletonSequence
    target: SkeletonSequence
    true_frames: np.ndarray | None = None  # source frame number per target frame
    true_clips: np.ndarray | None = None   # source clip index per target frame
    clip_of_source: np.ndarray | None = None  # clip index per source frame
    cuts: list = field(default_factory=list)  # target indices where the true source jumps


def build_source(clips: list[np.ndarray], camera: OrbitCamera) -> tuple[SkeletonSequence, np.ndarray, list[int]]:
    """Concatenate clips (each ``(F, 15, 3)`` at FPS) into one source with frame gaps."""
    frames, px, clip_id, starts = [], [], [], []
    start = 0
    for k, pts in enumerate(clips):
        starts.append(start)
        frames.append(np.arange(start, start + len(pts)))
        px.append(project(pts, camera))
        clip_id.append(np.full(len(pts), k))
        start += len(pts) + CLIP_GAP
    return (sequence(np.concatenate(px), np.concatenate(frames), camera.image_size, "source"),
            np.concatenate(clip_id), starts)


def retimed_case(name: str, clips: list[np.ndarray], segments, seed: int = 0,
                 body: float = 0.15, turn_deg: float = 4.0, roll_deg: float = 3.0,
                 noise_px: float = 1.0) -> Case:
    """``segments``: (clip, start second, target frames, speed) played one after another."""
    rng = np.random.default_rng(seed)
    cam = OrbitCamera(image_size=(1280, 720))
    source, clip_of, starts = build_source(clips, cam)
    pts_t, true_f, true_c, cuts = [], [], [], []
    for clip, t0, n, speed in segments:
        times = t0 + speed * np.arange(n) / FPS
        times = times[times * FPS <= len(clips[clip]) - 1]
        if pts_t:
            cuts.append(sum(len(p) for p in pts_t))
        pts_t.append(sample(clips[clip], FPS, times))
        true_f.append(starts[clip] + np.rint(times * FPS).astype(int))
        true_c.append(np.full(len(times), clip))
    scales = 1 + rng.uniform(-body, body, 15)
    pts = other_body(np.concatenate(pts_t), scales)
    cam_t = OrbitCamera(azimuth=turn_deg, elevation=turn_deg / 2, image_size=(1280, 720))
    px = project(pts, cam_t, roll_deg, 0.8, (40, -25), noise_px, rng)
    target = sequence(px, 1001 + np.arange(len(px)), cam_t.image_size, "target")
    return Case(name, source, target, np.concatenate(true_f), np.concatenate(true_c), clip_of, cuts)


def unseen_case(name: str, clips: list[np.ndarray], target_pts: np.ndarray, seed: int = 0,
                noise_px: float = 1.0) -> Case:
    """A target the source never saw; both are seen by a camera that follows the performer."""
    rng = np.random.default_rng(seed)
    cam = OrbitCamera(image_size=(1280, 720))
    source, clip_of, _ = build_source([following_view(c) for c in clips], cam)
    px = project(following_view(target_pts), cam, 0.0, 1.0, (0, 0), noise_px, rng)
    target = sequence(px, 1001 + np.arange(len(px)), cam.image_size, "target")
    return Case(name, source, target, clip_of_source=clip_of)


def limb_angle_error(a: SkeletonSequence, b: SkeletonSequence) -> np.ndarray:
    """``(F,)`` mean absolute difference, degrees, of the angles between adjacent limbs."""
    s = MatchSettings()
    fa, fb = pose_features(a, s), pose_features(b, s)
    ta = np.arctan2(fa.values[..., 1], fa.values[..., 0])
    tb = np.arctan2(fb.values[..., 1], fb.values[..., 0])
    d = np.abs((ta - tb + np.pi) % (2 * np.pi) - np.pi)
    both = fa.mask & fb.mask
    return np.degrees(np.where(both, d, 0).sum(axis=1) / np.maximum(both.sum(axis=1), 1))


def _freeze_glitches(moves: np.ndarray, allowed: int = 2, frames_per_glitch: int = 10) -> float:
    """Frozen frames beyond ``allowed`` repeats in a row, one glitch per 1/3 s of them."""
    excess = run = 0
    for m in list(moves) + [None]:
        if m == HOLD:
            run += 1
            continue
        excess += max(0, run - allowed)
        run = 0
    return excess / frames_per_glitch


def score(case: Case, index: np.ndarray, max_skip: int = 3, stutter_window: int = 10) -> dict:
    """How good a pick (source indices, one per target frame) is for ``case``."""
    src = case.source
    picked = SkeletonSequence(src.topology, case.target.frames, src.positions[index],
                              src.confidence[index], src.visible[index], src.fps, src.image_size)
    frames = case.source.frames[index]
    out = {"limb_angle_error": float(limb_angle_error(picked, case.target).mean())}
    out.update(remap_stats(index, case.source.frames, max_skip, stutter_window))
    moves = classify_moves(index, case.source.frames, max_skip)
    jumps = np.flatnonzero(moves == JUMP) + 1  # target index where the new pick shows
    seconds = len(index) / FPS
    if case.true_frames is not None:
        right = case.clip_of_source[index] == case.true_clips
        out["right_clip"] = float(right.mean())
        out["frame_error"] = float(np.abs(frames - case.true_frames)[right].mean()) if right.any() else np.inf
        near = [j for j in jumps if any(abs(j - c) <= 2 for c in case.cuts)]
        out["true_cuts"] = len(case.cuts)
        out["jumps_at_cuts"] = len(near)
        out["cuts_found"] = sum(any(abs(j - c) <= 2 for j in jumps) for c in case.cuts)
        stray = len(jumps) - len(near)
    else:
        stray = len(jumps)
    out["stray_jumps"] = int(stray)
    out["long_freezes"] = _freeze_glitches(moves)
    # One number to rank methods: pose distance plus one degree per visible glitch per second.
    glitches = stray + out["stutters"] + out["long_freezes"]
    out["score"] = out["limb_angle_error"] + glitches / seconds
    if case.true_frames is not None:
        out["score"] += 100 * (1 - out["right_clip"])
    return out


# --- the standard cases (real motion capture in ../shared/data/mocap) ----------------------

def _clip(mocap, rel, jmap=None):
    from usdsprite.formats.bvh import read_bvh
    return joints15(read_bvh(mocap / rel).resampled(FPS), jmap)


def standard_cases(mocap, jointmaps) -> list[Case]:
    """The quality cases of the test suite and the benchmark.

    ``mocap`` is ``shared/data/mocap``; ``jointmaps`` is ``samples/jointmaps``.
    Retimed: segments of the source clips at 0.6-1.6x, another body (+-15 % limbs),
    a camera turned 4 degrees and rolled 3, 1 px noise. Unseen: another actor's walk
    (pymo) against CMU and Xia walks, and a right-hand wave against waving, punching
    and kicking clips.
    """
    from pathlib import Path

    from usdsprite.core.rigs import load_joint_map
    mocap, jointmaps = Path(mocap), Path(jointmaps)
    cmu = [_clip(mocap, "cmu_131/131_01.bvh"), _clip(mocap, "cmu_131/131_03.bvh"),
           _clip(mocap, "cmu_01/01_01.bvh")[1:]]  # 01_01 frame 0 is an added T-pose
    xia = [_clip(mocap, f"xia_styles/{n}.bvh") for n in
           ("neutral_01_000", "angry_13_000", "old_13_000", "strutting_01_000", "depressed_18_000")]
    bandai = [_clip(mocap, f"bandai_namco/dataset-1_{n}_normal_001.bvh") for n in
              ("bye", "byebye", "punch", "kick")]
    pymo = _clip(mocap, "pymo_walk/AV_8Walk_Meredith_HVHA_Rep1.bvh",
                 load_joint_map(jointmaps / "pymo_walk.json"))
    wave = _clip(mocap, "bandai_namco/dataset-2_wave-right-hand_normal_001.bvh")
    return [
        retimed_case("cmu-retimed", cmu, [(1, 1.0, 90, 1.3), (0, 2.0, 120, 0.6),
                                          (2, 10.0, 100, 1.6), (0, 6.0, 80, 0.8)], seed=1),
        retimed_case("xia-retimed", xia, [(0, 0.5, 60, 0.7), (3, 0.3, 70, 1.5),
                                          (1, 0.2, 60, 1.2), (2, 0.5, 60, 0.6)], seed=2),
        unseen_case("unseen-walk", cmu[:2] + xia, pymo[:200], seed=3),
        unseen_case("unseen-wave", bandai, wave, seed=4),
    ]


def compare(case: Case, settings: MatchSettings = MatchSettings()) -> dict:
    """Scores of the matcher, per-frame nearest neighbour and DTW on ``case``."""
    from usdsprite.match.baselines import dtw_alignment, nearest_neighbour, pose_costs
    from usdsprite.match.matcher import match
    costs = pose_costs(case.source, case.target, settings)
    return {"matcher": score(case, match(case.source, case.target, settings).source_index),
            "nearest": score(case, nearest_neighbour(costs)),
            "dtw": score(case, dtw_alignment(costs))}
