"""Regenerate the codeless schema's plugin files in ``usdsprite/schemas/`` (shipped in the
package) from their source, ``schemas/schema.usda``.

Run ``.venv/bin/python schemas/generate.py`` after editing ``schema.usda`` (needs
``jinja2``, a test dependency). usdGenSchema leaves ``@PLUG_INFO_*@``
placeholders in ``plugInfo.json`` that only a CMake build would fill in; a
codeless schema loaded from a folder needs them to point at that folder, or USD
fails with "Failed to open schema layer".
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from usdsprite import SCHEMA_DIR

SOURCE = Path(__file__).resolve().parent / "schema.usda"

GENERATED = ("generatedSchema.usda", "plugInfo.json")
_PLACEHOLDERS = {
    "@PLUG_INFO_ROOT@": ".",
    "@PLUG_INFO_RESOURCE_PATH@": ".",
    "@PLUG_INFO_LIBRARY_PATH@": "",
}


def generate(schema: Path = SOURCE) -> dict[str, str]:
    """Run usdGenSchema on ``schema`` and return ``{file name: text}`` of its outputs."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [sys.executable, "-m", "pxr.Usd.usdGenSchema", str(schema), tmp],
            check=True, capture_output=True, text=True)
        texts = {name: (Path(tmp) / name).read_text() for name in GENERATED}
    plug = texts["plugInfo.json"]
    for key, value in _PLACEHOLDERS.items():
        plug = plug.replace(key, value)
    head, _, body = plug.partition("{")  # keep usdGenSchema's comment header
    info = json.loads("{" + body)
    for plugin in info["Plugins"]:
        plugin["Type"] = "resource"
    texts["plugInfo.json"] = head + json.dumps(info, indent=4, sort_keys=True) + "\n"
    return texts


def main() -> None:
    for name, text in generate().items():
        (SCHEMA_DIR / name).write_text(text)
        print(f"wrote {SCHEMA_DIR / name}")


if __name__ == "__main__":
    main()
