"""One remap being steered: its takes, target and settings, re-matched on request.

The server (:mod:`usdsprite.steer.server`) keeps no page's state: every request carries the
steering it is about (pins, excludes, joint weights, the jump and freeze prices), which
:meth:`Session.settings_of` checks value by value and lays over the settings the remap was
made with. Results are kept by their settings, so *Save* after *Re-match* matches nothing
again. Saving and approving compare the remap file's SHA-256 with the one the page loaded:
a second page's save, or a rerun, is never overwritten unseen.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from http import HTTPStatus
from pathlib import Path

import cv2
import numpy as np

from usdsprite.errors import InputError
from usdsprite.match.settings import MatchSettings
from usdsprite.steer import steering
from usdsprite.web.door import Refused

#: Frames are served as JPEGs at most the page's panel, width and height.
PANEL = (480, 360)
#: Target positions whose frames are encoded ahead of the one last asked for (and behind it).
WARM_AHEAD, WARM_BEHIND = 96, 24
#: What the frame cache may hold, bytes of JPEG.
CACHE_BYTES = 256 << 20
#: Candidates shown per target frame, and how far apart (source frames) two may lie.
CANDIDATES = 5
CANDIDATE_APART = 6
#: Results kept, by their settings.
RESULTS_KEPT = 8
#: The largest weight and price the page's sliders (and a request) may give.
MAX_WEIGHT = 2.0
MAX_PRICE = 10.0
PRICES = ("jump_penalty", "freeze_penalty")


def _fit(size) -> tuple[int, int]:
    """(width, height) of an image of ``size`` made to fit :data:`PANEL` (never larger)."""
    w, h = size
    k = min(PANEL[0] / w, PANEL[1] / h, 1.0)
    return max(1, int(round(w * k))), max(1, int(round(h * k)))


def _bad(reason: str) -> Refused:
    return Refused(HTTPStatus.BAD_REQUEST, reason)


def _whole(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(f"{what} must be a whole number, not {str(value)[:30]!r}")
    return value


def _number(value, what: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _bad(f"{what} must be a finite number, not {str(value)[:30]!r}")
    if not lo <= value <= hi:
        raise _bad(f"{what} {value:g} is outside {lo:g}-{hi:g}")
    return float(value)


class FrameCache:
    """JPEGs by key, the least recently used let go once they hold more than ``limit`` bytes."""

    def __init__(self, limit: int = CACHE_BYTES):
        self.limit, self.size = limit, 0
        self.items: OrderedDict = OrderedDict()
        self.lock = threading.Lock()

    def get(self, key):
        with self.lock:
            if key in self.items:
                self.items.move_to_end(key)
                return self.items[key]
        return None

    def put(self, key, data: bytes) -> None:
        with self.lock:
            if key in self.items:
                return
            self.items[key] = data
            self.size += len(data)
            while self.size > self.limit and len(self.items) > 1:
                _, old = self.items.popitem(last=False)
                self.size -= len(old)


class Session:
    """The remap at ``remap_path``, its takes (read again from their stages, as ``match``
    reads them), its target, and the footage each take was filmed in."""

    def __init__(self, remap_path, exr: str | None = None, steering_path=None,
                 cache_bytes: int = CACHE_BYTES):
        from usdsprite.formats.library import takes_of
        from usdsprite.formats.media import open_footage
        from usdsprite.formats.remap import read_remap_stage
        from usdsprite.formats.usdskel import read_skeleton_stage
        from usdsprite.match.takes import at_shared_level, gap_for, library
        from usdsprite.render import _Sources
        self.path = Path(remap_path)
        self.remap = remap = read_remap_stage(self.path)
        if remap.target is None:
            raise InputError("the remap names no target stage", path=self.path)
        # the stages ``match --source`` is given: each take's own, or the library it is in
        self.sources = list(dict.fromkeys(Path(t.stage) for t in remap.takes))
        self.takes = takes_of(self.sources)
        names = [t.ref.name for t in self.takes]
        if len(names) != len(remap.takes) or (len(names) > 1 and names != [t.name for t in remap.takes]):
            raise InputError(f"the remap's takes ({', '.join(t.name for t in remap.takes)}) are not "
                             f"its sources' takes now ({', '.join(names)}): match again",
                             path=self.path)
        target, _ = read_skeleton_stage(remap.target)
        # at the level of detail both sides have, as the match takes them
        shared, self.target, _ = at_shared_level([(t.ref.name, t.sequence) for t in self.takes], target)
        self.lib = library(shared, gap_for(MatchSettings.from_dict(remap.settings)))
        self.take_of, self.frame_of = (a.astype(np.int64) for a in
                                       self.lib.local(np.arange(self.lib.sequence.n_frames)))
        self.index = {(int(k), int(f)): i for i, (k, f) in enumerate(zip(self.take_of, self.frame_of))}
        self.json_path = self.path.with_suffix(".json") if self.path.with_suffix(".json").exists() else None
        self.steering_path = Path(steering_path) if steering_path else steering.default_steering_path(self.path)
        self.exr = exr
        self.readers = [None if t.footage is None else
                        _Sources(open_footage(t.footage.path, t.footage.frame_range[0], t.footage.fps),
                                 t.footage.color_space or None) for t in self.takes]
        self.decode = threading.Lock()  # one decoder per take, used by one request at a time
        self.cache = FrameCache(cache_bytes)
        self.results: OrderedDict = OrderedDict()
        self.features: OrderedDict = OrderedDict()
        self.lock = threading.Lock()  # saves and approvals, one at a time
        self._load(remap)
        self.shown = self.opened  # the picks the page shows last: what is encoded ahead
        self.asked = 0            # the target position the page asked for last
        self.moved = threading.Event()

    # --- what the page loads ------------------------------------------------------------
    def _load(self, remap=None) -> None:
        """The remap as it is on disk (``remap``: just read): its picks, settings and SHA-256
        (what a save compares)."""
        from usdsprite.formats.remap import read_remap_stage
        self.revision = steering.file_hash(self.path)
        self.remap = remap or read_remap_stage(self.path)
        self.on_disk = MatchSettings.from_dict(self.remap.settings)
        try:
            self.opened = self._picks_of(self.remap)
        except KeyError:
            raise InputError("the remap on disk now picks frames its takes had not when steer "
                             "started: start usdsprite steer again", path=self.path) from None

    def _picks_of(self, remap) -> np.ndarray:
        return np.array([self.index[(int(k), int(s))] for k, s in
                         zip(remap.source_takes.tolist(), remap.source_frames.tolist())], np.int64)

    @staticmethod
    def steering_of(settings) -> dict:
        """What the page steers, of ``settings``: the steering file's, its prices alone."""
        doc = steering.steering_doc(settings)
        del doc[steering.FORMAT_KEY]
        doc["settings"] = {k: doc["settings"][k] for k in PRICES}
        return doc

    def state(self) -> dict:
        """Everything the page draws from: both skeletons, the source's frames and takes, the
        steering and picks of the remap as it is on disk (read again when another page or a
        rerun changed it, so that reloading the page goes on from there)."""
        with self.lock:
            if steering.file_hash(self.path) != self.revision:
                self._load()
            remap, picks, settings = self.remap, self.opened, self.on_disk
        topo = self.target.topology
        rows = np.searchsorted(self.target.frames, remap.target_frames)
        return {
            "remap": str(self.path), "revision": self.revision, "steering_file": str(self.steering_path),
            "approval": steering.approval_of(self.path, remap),
            "joints": list(topo.names), "limbs": topo.limbs.tolist(), "fps": remap.fps,
            "takes": [t.ref.name for t in self.takes],
            "target": {"frames": remap.target_frames.tolist(), "image_size": list(self.target.image_size),
                       "positions": np.round(np.nan_to_num(self.target.positions[rows], nan=-1e4), 1).tolist()},
            "source": {"take": self.take_of.tolist(), "frame": self.frame_of.tolist(),
                       "image_size": list(self.lib.sequence.image_size),
                       "usable": self._features(settings)[1].usable.tolist()},
            "exr": bool(self.exr), "limits": {"weight": MAX_WEIGHT, "price": MAX_PRICE},
            "steering": self.steering_of(settings),
            "result": self._result_doc(picks, remap.cost, remap.stats),
        }

    def _result_doc(self, picks, cost, stats) -> dict:
        from usdsprite.match.review import pick_degrees
        deg = pick_degrees(self.lib.sequence, picks, self.target, self.remap.target_frames)
        return {"picks": picks.tolist(), "cost": np.round(np.asarray(cost, np.float64), 4).tolist(),
                "degrees": None if deg is None else np.round(deg, 2).tolist(),
                "counts": {k: stats.get(k) for k in ("jumps", "stutters", "longest_freeze")}}

    # --- steering, checked -------------------------------------------------------------
    def _frame_in_take(self, take: int, frame, what: str) -> int:
        frame = _whole(frame, what)
        seq = self.takes[take].sequence
        if not seq.frames[0] <= frame <= seq.frames[-1]:
            raise _bad(f"{what} {frame} is outside take {self.takes[take].ref.name!r} "
                       f"({seq.frames[0]}-{seq.frames[-1]})")
        return frame

    def _take(self, item: list, at: int, what: str) -> tuple[int, tuple]:
        """(take index, name tuple for the settings) of a pin's or exclude's optional take."""
        several = len(self.takes) > 1
        if len(item) == at:
            if several:
                raise _bad(f"a {what} must name its take (of {', '.join(t.ref.name for t in self.takes)})")
            return 0, ()
        name = item[at]
        names = [t.ref.name for t in self.takes]
        if not isinstance(name, str) or name not in names:
            raise _bad(f"{what}: no take {str(name)[:40]!r} (takes: {', '.join(names)})")
        return names.index(name), ((name,) if several else ())

    def settings_of(self, doc: dict):
        """The match settings a request's steering asks for, every value checked
        (:class:`~usdsprite.web.door.Refused` naming the first that is not)."""
        from usdsprite.errors import MatchError
        unknown = sorted(set(doc) - {"pins", "exclude", "joint_weights", "settings", "revision", "by"})
        if unknown:
            raise _bad(f"unknown field {str(unknown[0])[:40]!r} (pins, exclude, joint_weights, settings)")
        pins, exclude, weights = doc.get("pins", []), doc.get("exclude", []), doc.get("joint_weights", [])
        prices = doc.get("settings", {})
        if not all(isinstance(x, list) for x in (pins, exclude, weights)) or not isinstance(prices, dict):
            raise _bad("pins, exclude and joint_weights must be lists, settings an object")
        if len(pins) > len(self.remap.target_frames) or len(exclude) > 1000 or len(weights) > 1000:
            raise _bad("more pins or excludes than the shot has frames")
        targets = set(self.remap.target_frames.tolist())
        got_pins = []
        for p in pins:
            if not isinstance(p, list) or len(p) not in (2, 3):
                raise _bad("a pin is [target frame, source frame] or [target frame, source frame, take]")
            t = _whole(p[0], "a pin's target frame")
            if t not in targets:
                raise _bad(f"pin: target frame {t} is not in the shot "
                           f"({min(targets)}-{max(targets)})")
            k, name = self._take(p, 2, "pin")
            s = self._frame_in_take(k, p[1], "pin: source frame")
            if (k, s) not in self.index:
                raise _bad(f"pin: take {self.takes[k].ref.name!r} has no frame {s}")
            got_pins.append((t, s) + name)
        got_ex = []
        for e in exclude:
            if not isinstance(e, list) or len(e) not in (2, 3):
                raise _bad("an exclude is [first, last] or [first, last, take]")
            k, name = self._take(e, 2, "exclude")
            a, b = (self._frame_in_take(k, v, "exclude: source frame") for v in e[:2])
            if a > b:
                raise _bad(f"exclude {a}-{b}: the first frame comes after the last")
            got_ex.append((a, b) + name)
        names = set(self.target.topology.names)
        got_w = []
        for w in weights:
            if not isinstance(w, list) or len(w) != 2 or not isinstance(w[0], str) or w[0] not in names:
                raise _bad(f"a joint weight is [joint, weight] with a joint of the skeleton, not {str(w)[:40]}")
            got_w.append((w[0], _number(w[1], f"the weight of {w[0]}", 0.0, MAX_WEIGHT)))
        changes = {}
        for k, v in prices.items():
            if k not in PRICES:
                raise _bad(f"settings: {str(k)[:40]!r} is not steered here ({', '.join(PRICES)})")
            changes[k] = _number(v, k, 0.0, MAX_PRICE)
        try:
            return self.on_disk.replace(pins=tuple(got_pins), exclude=tuple(got_ex),
                                     joint_weights=tuple(got_w), **changes)
        except MatchError as exc:
            raise _bad(str(exc)) from None

    # --- matching ----------------------------------------------------------------------
    def result(self, settings):
        """(result, its picks as library positions) of ``settings``, kept for the next ask."""
        import json

        from usdsprite.errors import MatchError
        from usdsprite.match.takes import match_takes
        key = json.dumps(settings.as_dict(), sort_keys=True)
        with self.lock:
            if key in self.results:
                self.results.move_to_end(key)
                return self.results[key]
        try:
            result, _ = match_takes([(t.ref.name, t.sequence) for t in self.takes], self.target, settings)
        except MatchError as exc:
            raise _bad(f"the match cannot honour this: {str(exc).split(' [')[0]}") from None
        picks = np.array([self.index[(int(k), int(s))] for k, s in
                          zip(result.source_takes.tolist(), result.source_frames.tolist())], np.int64)
        with self.lock:
            self.results[key] = (result, picks)
            while len(self.results) > RESULTS_KEPT:
                self.results.popitem(last=False)
        return result, picks

    def rematch(self, doc: dict) -> dict:
        result, picks = self.result(self.settings_of(doc))
        self.shown = picks
        self.moved.set()
        return self._result_doc(picks, result.cost, result.stats)

    def _showing(self, settings) -> None:
        """The page shows the result of ``settings`` (an undo or redo goes back to one): its
        frames are the ones to encode ahead."""
        import json
        if settings == self.on_disk:
            picks = self.opened
        else:
            kept = self.results.get(json.dumps(settings.as_dict(), sort_keys=True))
            picks = self.shown if kept is None else kept[1]
        if picks is not self.shown:
            self.shown = picks
            self.moved.set()

    def _features(self, settings):
        """(target features, library features) under ``settings``' weights (the roll off the
        target's, as the match takes it), kept by the settings that shape them."""
        from usdsprite.match.features import estimate_roll, pose_features
        key = (settings.joint_weights, settings.angle_weight, settings.ratio_weight,
               settings.direction_weight, settings.max_roll, settings.min_confidence,
               settings.missing_cost, settings.min_terms)
        with self.lock:
            if key in self.features:
                return self.features[key]
        lib_settings = self.lib.on_library(settings)
        roll = estimate_roll(self.lib.sequence, self.target, lib_settings)
        made = (pose_features(self.target, lib_settings, roll), pose_features(self.lib.sequence, lib_settings))
        with self.lock:
            self.features[key] = made
            while len(self.features) > 4:
                self.features.popitem(last=False)
        return made

    def why(self, doc: dict) -> dict:
        """For target position ``i`` showing library frame ``pick``: the pose cost split per
        limb, and the :data:`CANDIDATES` best source frames (each the best of its
        neighbourhood, excluded and unusable frames left out) with their costs."""
        from usdsprite.match.features import cost_block, embed, term_costs, term_names
        from usdsprite.match.review import pick_degrees
        i = _whole(doc.get("i"), "i")
        pick = _whole(doc.get("pick"), "pick")
        if not 0 <= i < len(self.remap.target_frames) or not 0 <= pick < len(self.take_of):
            raise _bad(f"no target position {i} or library frame {pick}")
        settings = self.settings_of({k: v for k, v in doc.items() if k not in ("i", "pick")})
        self._showing(settings)
        tfeat, sfeat = self._features(settings)
        row = int(np.searchsorted(self.target.frames, self.remap.target_frames[i]))
        split = term_costs(tfeat, row, sfeat, pick)
        names = term_names(self.target.topology, settings)
        order = np.argsort(-split)
        cost = cost_block(embed(tfeat.take(row), "left"), embed(sfeat, "right"), tfeat.constant)[0]
        cost = cost.astype(np.float64)
        excluded = np.zeros(len(cost), bool)
        for e in self.lib.on_library(settings).exclude:
            excluded |= (self.lib.sequence.frames >= e[0]) & (self.lib.sequence.frames <= e[1])
        cost[~sfeat.usable | excluded] = np.inf
        found = []
        for j in np.argsort(cost, kind="stable"):
            if not np.isfinite(cost[j]) or len(found) == CANDIDATES:
                break
            if all(self.take_of[j] != self.take_of[f] or abs(int(j) - f) > CANDIDATE_APART for f in found):
                found.append(int(j))
        deg = pick_degrees(self.lib.sequence, np.array([pick] + found), self.target,
                           np.repeat(self.remap.target_frames[i], 1 + len(found)))
        seq = self.lib.sequence

        def frame(j):
            return {"index": j, "take": self.takes[self.take_of[j]].ref.name, "frame": int(self.frame_of[j]),
                    "positions": np.round(np.nan_to_num(seq.positions[j], nan=-1e4), 1).tolist()}
        return {"i": i, "pick": {**frame(pick), "cost": round(float(split.sum()), 4),
                                 "degrees": None if deg is None else round(float(deg[0]), 2)},
                "split": [[names[p], round(float(split[p]), 4)] for p in order if split[p] > 0][:12],
                "candidates": [{**frame(j), "cost": round(float(cost[j]), 4),
                                "degrees": None if deg is None else round(float(deg[1 + n]), 2)}
                               for n, j in enumerate(found)]}

    # --- frames ------------------------------------------------------------------------
    def source_jpeg(self, index: int) -> bytes:
        """Library frame ``index`` as filmed, a JPEG the size of the page's panel (:data:`PANEL`)."""
        from usdsprite.report import to_8bit
        if not 0 <= index < len(self.take_of):
            raise KeyError(index)
        hit = self.cache.get(("source", index))
        if hit is not None:
            return hit
        take, frame = int(self.take_of[index]), int(self.frame_of[index])
        w, h = _fit(self.lib.sequence.image_size)
        if self.readers[take] is None:
            img = np.zeros((h, w, 3), np.uint8)
        else:
            with self.decode:
                pixels, _, space = self.readers[take].pixels(frame)
            # made small first, then shown: the conversion costs per pixel
            img = to_8bit(cv2.resize(pixels, (w, h), interpolation=cv2.INTER_AREA), space)
        data = self._jpeg(img)
        self.cache.put(("source", index), data)
        return data

    def sprite_jpeg(self, i: int) -> bytes:
        """The rendered EXR of target position ``i`` (``--exr``), through the OCIO view."""
        import OpenImageIO as oiio

        from usdsprite.formats.media import frame_path
        from usdsprite.report import thumbnail
        if not self.exr or not 0 <= i < len(self.remap.target_frames):
            raise KeyError(i)
        hit = self.cache.get(("sprite", i))
        if hit is not None:
            return hit
        path = frame_path(self.exr, int(self.remap.target_frames[i]))
        if not Path(path).exists():
            raise KeyError(i)
        buf = oiio.ImageBuf(str(path))
        spec = buf.spec()
        space = spec.get_string_attribute("oiio:ColorSpace") or "lin_rec709_scene"
        data = self._jpeg(thumbnail(buf, space, _fit((spec.full_width or spec.width,
                                                      spec.full_height or spec.height))[1]))
        self.cache.put(("sprite", i), data)
        return data

    @staticmethod
    def _jpeg(img: np.ndarray) -> bytes:
        return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()

    def frame_jpeg(self, i: int, pick: int) -> tuple[bytes, str]:
        """(JPEG, ``"sprite"`` or ``"footage"``) of target position ``i`` showing library
        frame ``pick``: the rendered sprite while the pick there is the one rendered
        (``--exr``), else the footage frame; the frames from there on are encoded ahead."""
        if not 0 <= i < len(self.opened) or not 0 <= pick < len(self.take_of):
            raise KeyError(i)
        self.asked = i
        self.moved.set()
        return self._shown_jpeg(i, pick)

    def _shown_jpeg(self, i: int, pick: int) -> tuple[bytes, str]:
        if self.exr and pick == int(self.opened[i]):
            try:
                return self.sprite_jpeg(i), "sprite"
            except KeyError:
                pass  # not rendered (yet): the footage
        return self.source_jpeg(pick), "footage"

    def warm(self, stop: threading.Event | None = None) -> None:
        """Encode the frames around the one the page asked for last, ahead first (scrubbing
        goes forward more than back); then wait for the page to move. The matcher's kernels
        are loaded first, so that the first re-match does not wait for them."""
        from usdsprite.match.matcher import warm_up
        warm_up()
        stop = stop or threading.Event()
        while not stop.is_set():
            self.moved.clear()
            at, shown = self.asked, self.shown
            n = len(shown)
            order = [*range(at, min(n, at + WARM_AHEAD + 1)), *range(at - 1, max(-1, at - WARM_BEHIND - 1), -1)]
            for i in order:
                if self.moved.is_set() or stop.is_set():
                    break
                try:
                    self._shown_jpeg(i, int(shown[i]))
                except Exception:  # noqa: BLE001 - a frame that fails says so when it is asked for
                    pass
            else:
                self.moved.wait(0.5)

    # --- save and approve --------------------------------------------------------------
    def _unchanged(self, doc: dict) -> None:
        if doc.get("revision") != self.revision or steering.file_hash(self.path) != self.revision:
            raise Refused(HTTPStatus.CONFLICT, f"{self.path.name} changed since this page loaded it "
                          "(another page saved it, or a rerun): reload the page to see it; nothing "
                          "was written")

    def save(self, doc: dict) -> dict:
        """Write the steering file and the remap matched with it (the previous remap kept as
        its undo file), recording the command that remakes it."""
        from usdsprite.formats.remap import write_remap
        settings = self.settings_of(doc)
        result, picks = self.result(settings)
        command = steering.command(self.sources, self.remap.target, self.path, self.steering_path,
                                   self.json_path)
        with self.lock:
            self._unchanged(doc)
            steering.write_steering(self.steering_path, settings)
            undo = steering.keep_previous(self.path)
            write_remap(result, [t.ref for t in self.takes], self.remap.target, self.path, command,
                        self.target.image_size, self.json_path)
            self._load()
        return {"saved": [str(self.path), str(self.steering_path)] + ([str(self.json_path)] if self.json_path else []),
                "undo": str(undo) if undo else None, "revision": self.revision, "command": command}

    def approve(self, doc: dict) -> dict:
        by = doc.get("by")
        if by is not None and (not isinstance(by, str) or not by.strip() or len(by) > 80
                               or not by.isprintable()):
            raise _bad("by must be a name of at most 80 printable characters")
        with self.lock:
            self._unchanged(doc)
            approval = steering.approve(self.path, by)
            self.revision = steering.file_hash(self.path)
        return {"approval": {**approval, "holds": True}, "revision": self.revision}
