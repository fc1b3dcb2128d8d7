"""Matching cases with known answers, built from real motion capture, and their scores.

A *retimed* case has a source made of several clips and a target made of segments of
those clips played at another speed, by another body (limb lengths changed), through
another camera (a few degrees of turn and roll), so the true source frame of every target
frame is known. Variants add what real targets bring: an edit of several shots with the
person placed elsewhere in each and a bystander, routed through OpenPose files and the
real importer; a camera rolled 10 degrees; limbs +-20 %; detector noise (joints dropping
out for a few frames, both legs swapped for single frames as OpenPose does, 3 px jitter).
An *unseen* case has a target whose motion the source never saw; there the pose error
and the smoothness are scored.

The headline figure is what the viewer sees: the mean on-screen limb-direction error, in
degrees, between the chosen source frame and the target's clean pose (the pose before
detector noise, through the target's camera without its roll: the roll and the noise are
what the matcher must see through, not what the animator asked for). Glitches are counted
beside it, never folded in. Used by the quality tests and ``benchmarks/match_quality.py``.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usdsprite.core.projection import OrbitCamera, project_orbit
from usdsprite.core.rigs import heading, joints15, turned_about_vertical
from usdsprite.core.skeleton import HUMAN15, SkeletonSequence
from usdsprite.match.features import limb_angles, mean_gap
from usdsprite.match.settings import MatchSettings
from usdsprite.match.stats import JUMP, classify_moves, remap_stats

FPS = 30.0
CLIP_GAP = 100  # frame numbers left free between source clips


def following_view(pts: np.ndarray, seconds: float = 1.0) -> np.ndarray:
    """The clip seen by a camera that keeps facing the performer (heading smoothed)."""
    h = np.unwrap(heading(pts))
    k = max(1, int(seconds * FPS))
    kernel = np.ones(k) / k
    smooth = np.convolve(np.pad(h, (k // 2, k - 1 - k // 2), mode="edge"), kernel, mode="valid")
    return turned_about_vertical(pts, smooth)


def sample(pts: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """Positions at ``times`` (seconds), linearly interpolated."""
    f = np.clip(times * fps, 0, len(pts) - 1)
    i0 = np.floor(f).astype(int)
    i1 = np.minimum(i0 + 1, len(pts) - 1)
    w = (f - i0)[:, None, None]
    return pts[i0] * (1 - w) + pts[i1] * w


def topology_of(n_joints: int):
    """The human skeleton of ``n_joints`` joints: the body, with feet, with feet and hands."""
    from usdsprite.core.skeleton import HUMAN_FEET, HUMAN_FULL
    return {15: HUMAN15, HUMAN_FEET.n_joints: HUMAN_FEET, HUMAN_FULL.n_joints: HUMAN_FULL}[n_joints]


def body_scales(rng, body: float, n_joints: int) -> np.ndarray:
    """Per joint, how much longer its limb is in another body: 15 draws for the body's joints
    (the same draws whatever the level), a detail joint's limb as its parent's."""
    scales = 1 + rng.uniform(-body, body, 15)
    topo = topology_of(n_joints)
    return np.r_[scales, scales[topo.parents[15:]]]


def other_body(pts: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Change every limb's length by ``scales[j]`` (per child joint), keeping the angles."""
    out = pts.copy()
    for j, p in enumerate(topology_of(pts.shape[1]).parents):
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


def sequence(px: np.ndarray, frames, image_size=(1280, 720), origin="case",
             confidence=None) -> SkeletonSequence:
    conf = np.ones(px.shape[:2]) if confidence is None else confidence
    return SkeletonSequence(topology_of(px.shape[1]), np.asarray(frames), px, conf, conf > 0, FPS,
                            image_size, origin)


@dataclass(frozen=True)
class DetectorNoise:
    """What a 2D detector does to a pose sequence (OpenPose-like), seeded."""

    jitter_px: float = 3.0       # Gaussian, per joint and frame
    dropout_rate: float = 0.015  # per joint and frame: a run of 2-5 frames starts missing
    swap_rate: float = 0.03      # share of frames with both legs swapped left for right

    def apply(self, px: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
        px = px + rng.normal(0, self.jitter_px, px.shape)
        conf = rng.uniform(0.4, 0.95, px.shape[:2])
        n = len(px)
        for f, j in zip(*np.nonzero(rng.uniform(size=px.shape[:2]) < self.dropout_rate)):
            conf[f:f + int(rng.integers(2, 6)), j] = 0.0
        legs = [HUMAN15.index(f"{side}_{part}") for part in ("hip", "knee", "ankle")
                for side in ("r", "l")]
        swap = np.flatnonzero(rng.uniform(size=n) < self.swap_rate)
        for f in swap:
            px[f, legs] = px[f, legs].reshape(3, 2, 2)[:, ::-1].reshape(6, 2)
        px[conf == 0] = np.nan
        return px, conf


@dataclass
class Case:
    """A source, a target and (for retimed cases) the true source frame of each target frame.

    ``target`` is what the matcher is given; ``truth`` is the clean pose the target
    stands for (no detector noise, no camera roll), against which the choice is scored.
    ``tuned`` marks the cases the defaults were chosen on.
    """

    name: str
    source: SkeletonSequence
    target: SkeletonSequence
    truth: SkeletonSequence
    true_frames: np.ndarray | None = None  # source frame number per target frame
    true_clips: np.ndarray | None = None   # source clip index per target frame
    clip_of_source: np.ndarray | None = None  # clip index per source frame
    cuts: list = field(default_factory=list)  # target indices where the true source jumps
    tuned: bool = False

    @property
    def retimed(self) -> bool:
        return self.true_frames is not None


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


def _through_openpose(px: np.ndarray, conf: np.ndarray, shots: list[tuple[int, int]], rng,
                      bystander: np.ndarray | None) -> SkeletonSequence:
    """The target edited from ``shots`` (target index ranges): the person placed elsewhere and
    at another size in each shot, a smaller bystander in every other shot, written as
    OpenPose BODY_25 files and read back by the importer that users run. With no
    ``bystander``, the target as it is, through the same files and importer."""
    from usdsprite.core.keypoints import BODY_25, BODY_25_FEET
    from usdsprite.importers import import_openpose

    w, h = 1280, 720
    names = topology_of(px.shape[1]).names  # the feet go to BODY_25's big toes and heels
    slots = list(range(15)) + [BODY_25.index(BODY_25_FEET[n]) for n in names[15:] if n in BODY_25_FEET]
    joints = list(range(15)) + [names.index(n) for n in names[15:] if n in BODY_25_FEET]
    placed = px.copy()
    by = np.full_like(px, np.nan)
    for k, (a, b) in enumerate(shots if bystander is not None else ()):
        c = np.nanmean(px[a:b].reshape(-1, 2), axis=0)
        scale = rng.uniform(0.7, 1.0)
        spot = np.array([rng.uniform(0.25, 0.75) * w, rng.uniform(0.4, 0.6) * h])
        placed[a:b] = (px[a:b] - c) * scale + spot
        if k % 2:
            bc = np.nanmean(bystander[a:b].reshape(-1, 2), axis=0)
            other = np.array([w - spot[0], spot[1] - 0.1 * h])
            by[a:b] = (bystander[a:b] - bc) * scale * 0.45 + other
    with tempfile.TemporaryDirectory() as tmp:
        for t in range(len(px)):
            people = []
            for pose, cf in ((placed[t], conf[t]), (by[t], np.full(len(names), 0.7))):
                if np.isnan(pose).all():
                    continue
                kp = np.zeros((25, 3))
                pose, cf = pose[joints], cf[joints]
                seen = ~np.isnan(pose[:, 0]) & (cf > 0)
                kp[slots, :2] = np.where(seen[:, None], pose, 0.0)
                kp[slots, 2] = np.where(seen, cf, 0.0)
                people.append({"person_id": [-1], "pose_keypoints_2d": kp.ravel().tolist()})
            if t % 2:
                people.reverse()  # the detector's order says nothing
            Path(tmp, f"edit_{t:012d}_keypoints.json").write_text(json.dumps({"people": people}))
        seq = import_openpose(tmp, fps=FPS, image_size=(w, h))
    return seq.renumbered(1001)


def retimed_case(name: str, clips: list[np.ndarray], segments, seed: int = 0,
                 body: float = 0.15, turn_deg: float = 4.0, roll_deg: float = 3.0,
                 noise_px: float = 1.0, detector: DetectorNoise | None = None,
                 edited: bool = False, tuned: bool = False) -> Case:
    """``segments``: (clip, start second, target frames, speed) played one after another.

    ``edited`` places each segment elsewhere in the image with a bystander and routes the
    target through OpenPose files; ``detector`` adds detector noise to the target.
    """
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
    pts = np.concatenate(pts_t)
    pts = other_body(pts, body_scales(rng, body, pts.shape[1]))
    cam_t = OrbitCamera(azimuth=turn_deg, elevation=turn_deg / 2, image_size=(1280, 720))
    frames = 1001 + np.arange(len(pts))
    truth = sequence(project(pts, cam_t, 0.0, 0.8, (40, -25)), frames, cam_t.image_size, "truth")
    px = project(pts, cam_t, roll_deg, 0.8, (40, -25), noise_px, rng)
    conf = np.ones(px.shape[:2])
    if detector is not None:
        px, conf = detector.apply(px, rng)
    if edited:
        bounds = [0, *cuts, len(px)]
        other = (clips[(segments[0][0] + 1) % len(clips)])
        by = project(sample(other, FPS, (np.arange(len(px)) % len(other)) / FPS), cam)
        target = _through_openpose(px, conf, list(zip(bounds[:-1], bounds[1:])), rng, by)
    elif detector is not None:  # what a detector gives comes through the importer
        target = _through_openpose(px, conf, [(0, len(px))], rng, None)
    else:
        target = sequence(px, frames, cam_t.image_size, "target", conf)
    return Case(name, source, target, truth, np.concatenate(true_f), np.concatenate(true_c), clip_of,
                cuts, tuned)


def unseen_case(name: str, clips: list[np.ndarray], target_pts: np.ndarray, seed: int = 0,
                noise_px: float = 1.0, tuned: bool = False) -> Case:
    """A target the source never saw; both are seen by a camera that follows the performer."""
    rng = np.random.default_rng(seed)
    cam = OrbitCamera(image_size=(1280, 720))
    source, clip_of, _ = build_source([following_view(c) for c in clips], cam)
    clean = project(following_view(target_pts), cam)
    px = clean + rng.normal(0, noise_px, clean.shape)
    frames = 1001 + np.arange(len(px))
    return Case(name, source, sequence(px, frames, cam.image_size, "target"),
                sequence(clean, frames, cam.image_size, "truth"), clip_of_source=clip_of, tuned=tuned)


def limb_direction_error(a: SkeletonSequence, b: SkeletonSequence) -> np.ndarray:
    """``(F,)`` degrees: mean over the limbs of how far apart they point on screen."""
    return mean_gap(limb_angles(a.positions, a.topology), limb_angles(b.positions, b.topology))


def score(case: Case, index: np.ndarray, max_skip: int = 3, stutter_window: int = 10) -> dict:
    """How good a pick (source indices, one per target frame) is for ``case``."""
    src = case.source
    picked = SkeletonSequence(src.topology, case.truth.frames, src.positions[index],
                              src.confidence[index], src.visible[index], src.fps, src.image_size)
    frames = case.source.frames[index]
    err = limb_direction_error(picked, case.truth)
    out = {"limb_dir_error": float(err.mean()), "p90_error": float(np.percentile(err, 90))}
    out.update(remap_stats(index, case.source.frames, max_skip, stutter_window))
    moves = classify_moves(index, case.source.frames, max_skip)
    jumps = np.flatnonzero(moves == JUMP) + 1  # target index where the new pick shows
    if case.retimed:
        right = case.clip_of_source[index] == case.true_clips
        out["right_clip"] = float(right.mean())
        out["frame_error"] = float(np.abs(frames - case.true_frames)[right].mean()) if right.any() else np.inf
        near = [j for j in jumps if any(abs(j - c) <= 2 for c in case.cuts)]
        out["true_cuts"] = len(case.cuts)
        out["cuts_found"] = sum(any(abs(j - c) <= 2 for j in jumps) for c in case.cuts)
        out["stray_jumps"] = len(jumps) - len(near)
    return out


def least_error(case: Case, rows: int = 2048) -> float:
    """The mean limb-direction error of the best source frame for each target frame on its
    own, against the clean pose: what any choice of frames could reach at most (an oracle
    with the answer in hand, no time model, jumps free)."""
    src = limb_angles(case.source.positions, case.source.topology)
    clean = limb_angles(case.truth.positions, case.truth.topology)
    best = np.full(len(clean), np.inf)
    for a in range(0, len(src), rows):
        best = np.minimum(best, mean_gap(clean[:, None, :], src[None, a:a + rows, :]).min(axis=1))
    return float(best.mean())


#: The goals the quality tests hold every case to (see :func:`goals_missed`).
RETIMED_ERROR_RATIO = 0.8   # limb-direction error at most this times nearest neighbour's
UNSEEN_ERROR_RATIO = 1.05
UNSEEN_JUMP_RATIO = 0.2


def goals_missed(case: Case, res: dict) -> list[str]:
    """The goals ``res`` (from :func:`compare`) misses on ``case``; empty when all are met."""
    m, nn = res["matcher"], res["nearest"]
    out = []
    if case.retimed:
        if m["limb_dir_error"] > RETIMED_ERROR_RATIO * nn["limb_dir_error"]:
            out.append(f"error {m['limb_dir_error']:.2f} > {RETIMED_ERROR_RATIO} x nearest "
                       f"{nn['limb_dir_error']:.2f}")
        if m["right_clip"] < 0.99:
            out.append(f"right clip {m['right_clip']:.3f} < 0.99")
        if m["jumps"] > m["true_cuts"] + 1:
            out.append(f"{m['jumps']} jumps > {m['true_cuts']} true cuts + 1")
        if m["longest_freeze"] > 2:
            out.append(f"longest freeze {m['longest_freeze']} > 2")
    else:
        if m["limb_dir_error"] > UNSEEN_ERROR_RATIO * nn["limb_dir_error"]:
            out.append(f"error {m['limb_dir_error']:.2f} > {UNSEEN_ERROR_RATIO} x nearest "
                       f"{nn['limb_dir_error']:.2f}")
        if m["jumps"] > UNSEEN_JUMP_RATIO * nn["jumps"]:
            out.append(f"{m['jumps']} jumps > {UNSEEN_JUMP_RATIO} x nearest's {nn['jumps']}")
    if m["stutters"]:
        out.append(f"{m['stutters']} stutters")
    return out


# --- the standard cases (real motion capture in ../shared/data/mocap) ----------------------

def _clip(mocap, rel, jmap=None, topology=HUMAN15):
    from usdsprite.formats.bvh import read_bvh
    return joints15(read_bvh(mocap / rel).resampled(FPS), jmap, topology)


CMU_CLIPS = ("cmu_131/131_01.bvh", "cmu_131/131_03.bvh", "cmu_01/01_01.bvh")
CMU_SEGMENTS = [(1, 1.0, 90, 1.3), (0, 2.0, 120, 0.6), (2, 10.0, 100, 1.6), (0, 6.0, 80, 0.8)]
XIA_CLIPS = tuple(f"xia_styles/{n}.bvh" for n in
                  ("neutral_01_000", "angry_13_000", "old_13_000", "strutting_01_000", "depressed_18_000"))
XIA_SEGMENTS = [(0, 0.5, 60, 0.7), (3, 0.3, 70, 1.5), (1, 0.2, 60, 1.2), (2, 0.5, 60, 0.6)]


def _clips(mocap: Path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    cmu = [_clip(mocap, n) for n in CMU_CLIPS]
    cmu[2] = cmu[2][1:]  # 01_01 frame 0 is an added T-pose
    return cmu, [_clip(mocap, n) for n in XIA_CLIPS]


def edited_cases(mocap, seeds, kinds=("cmu", "xia"), detector=(False, True)):
    """Edited retimed targets (shots placed elsewhere, a bystander in every other one,
    through OpenPose files and the importer), one per seed, clip set and noise: how often
    an edit's person is lost, over many edits rather than the two of the table."""
    cmu, xia = _clips(Path(mocap))
    for seed in seeds:
        for kind in kinds:
            clips, segments = (cmu, CMU_SEGMENTS) if kind == "cmu" else (xia, XIA_SEGMENTS)
            for noisy in detector:
                yield retimed_case(f"{kind}-edited-{seed}{'-detector' if noisy else ''}", clips,
                                   segments, seed=seed, edited=True,
                                   detector=DetectorNoise() if noisy else None)


#: The retimed variants of the table, as keyword arguments of :func:`retimed_case`.
VARIANTS = {"retimed": {}, "rolled": dict(roll_deg=10.0), "body": dict(body=0.2),
            "detector": dict(detector=DetectorNoise()),
            "all": dict(body=0.2, roll_deg=6.0, detector=DetectorNoise(), edited=True)}


def seeded_cases(mocap, seeds, variants=VARIANTS):
    """The retimed variants (CMU and Xia) for each of ``seeds``: other draws of the speeds'
    noise, the body, the camera and the detector's noise than the table's one each."""
    cmu, xia = _clips(Path(mocap))
    for seed in seeds:
        for kind, clips, segments in (("cmu", cmu, CMU_SEGMENTS), ("xia", xia, XIA_SEGMENTS)):
            for name, kw in variants.items():
                yield retimed_case(f"{kind}-{name}", clips, segments, seed=seed, **kw)


def standard_cases(mocap, jointmaps) -> list[Case]:
    """The quality cases of the test suite and the benchmark.

    ``mocap`` is ``shared/data/mocap``; ``jointmaps`` is ``samples/jointmaps``. The CMU
    cases and the unseen walk are the ones the defaults were tuned on (``tuned``); the Xia
    cases and the unseen wave were not looked at while tuning.
    Retimed: segments of the source clips at 0.6-1.6x, another body (+-15 % limbs), a
    camera turned 4 degrees and rolled 3, 1 px noise; the variants as in the module's
    opening. Unseen: another actor's walk (pymo) against CMU and Xia walks, and a
    right-hand wave against waving, punching and kicking clips.
    """
    from usdsprite.core.rigs import load_joint_map
    mocap, jointmaps = Path(mocap), Path(jointmaps)
    cmu, xia = _clips(mocap)
    bandai = [_clip(mocap, f"bandai_namco/dataset-1_{n}_normal_001.bvh") for n in
              ("bye", "byebye", "punch", "kick")]
    pymo = _clip(mocap, "pymo_walk/AV_8Walk_Meredith_HVHA_Rep1.bvh",
                 load_joint_map(jointmaps / "pymo_walk.json"))
    wave = _clip(mocap, "bandai_namco/dataset-2_wave-right-hand_normal_001.bvh")
    noisy = DetectorNoise()
    return [
        retimed_case("cmu-retimed", cmu, CMU_SEGMENTS, seed=1, tuned=True),
        retimed_case("cmu-detector", cmu, CMU_SEGMENTS, seed=5, body=0.2, roll_deg=6.0,
                     detector=noisy, edited=True, tuned=True),
        retimed_case("xia-retimed", xia, XIA_SEGMENTS, seed=2),
        retimed_case("xia-edited", xia, XIA_SEGMENTS, seed=6, edited=True),
        retimed_case("xia-rolled", xia, XIA_SEGMENTS, seed=7, roll_deg=10.0),
        retimed_case("xia-body", xia, XIA_SEGMENTS, seed=8, body=0.2),
        retimed_case("xia-detector", xia, XIA_SEGMENTS, seed=9, detector=noisy),
        unseen_case("unseen-walk", cmu[:2] + xia, pymo[:200], seed=3, tuned=True),
        unseen_case("unseen-wave", bandai, wave, seed=4),
    ]


#: Nearest neighbour's feature sets; the table shows the best one per case.
NEAREST_FEATURES = {
    "relative": dict(direction_weight=0.0, angle_weight=1.0),
    "direction": dict(angle_weight=0.0, ratio_weight=0.0, max_roll=0.0),
    "matcher": {},
}


def compare(case: Case, settings: MatchSettings = MatchSettings()) -> dict:
    """Scores of the matcher, per-frame nearest neighbour (with whichever of its feature sets
    does best on the case, named in ``features``), DTW and, on retimed cases, the true
    frames themselves (the error a perfect pick still has: the target falls between
    source frames and is another body through another camera)."""
    from harness.baselines import dtw_alignment, nearest_neighbour, pose_costs
    from usdsprite.match.matcher import match
    nearest = None
    for name, change in NEAREST_FEATURES.items():
        sc = score(case, nearest_neighbour(pose_costs(case.source, case.target,
                                                      settings.replace(**change))))
        if nearest is None or sc["limb_dir_error"] < nearest["limb_dir_error"]:
            nearest = {**sc, "features": name}
    out = {"matcher": score(case, match(case.source, case.target, settings).source_index),
           "nearest": nearest,
           "dtw": score(case, dtw_alignment(pose_costs(case.source, case.target, settings)))}
    if case.retimed:  # the floor: the frames the target was made from
        out["true frames"] = score(case, np.searchsorted(case.source.frames, case.true_frames))
    return out
