"""``usdsprite annotate``: a page on 127.0.0.1 to click joints, mark occlusions and try the tracker.

The server (:mod:`usdsprite.annotate.server`) serves the page and the footage's
frames, runs the tracker on request, and saves what the user gave in the folder
``usdsprite track --annotations`` reads: ``init.json`` and ``key_NNNN.json`` (joints
JSON: ``{"frame": N, "joints": {...}}``) and ``occluded.txt`` (one ``JOINT:FIRST-LAST``
a line).
"""

from __future__ import annotations

import json
from pathlib import Path

from usdsprite.errors import InputError, OutputError


def load_annotations(folder) -> dict:
    """``{"init": path or None, "keys": [path, ...], "occluded": [spec, ...]}`` of a folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not an annotations folder", path=folder)
    init = folder / "init.json"
    occl = folder / "occluded.txt"
    specs = [ln.strip() for ln in occl.read_text().splitlines() if ln.strip()] if occl.exists() else []
    return {"init": init if init.exists() else None,
            "keys": sorted(folder.glob("key_*.json")), "occluded": specs}


def save_annotations(folder, init: dict | None, keys: list[dict], occluded: list[str]) -> list[Path]:
    """Write the annotations (each file whole: temporary name, then rename); return the files."""
    import os

    from usdsprite.io.atomic import temporary_beside

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the folder: {exc.strerror}", path=folder) from None
    docs = {}
    if init:
        docs["init.json"] = json.dumps(init, indent=1)
    for key in keys:
        docs[f"key_{int(key['frame']):04d}.json"] = json.dumps(key, indent=1)
    docs["occluded.txt"] = "".join(f"{s}\n" for s in occluded)
    for old in folder.glob("key_*.json"):
        if old.name not in docs:
            old.unlink()
    written = []
    for name, text in docs.items():
        tmp = temporary_beside(folder / name)
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, folder / name)
        written.append(folder / name)
    return written
