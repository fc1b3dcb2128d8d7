"""The core works on numpy arrays and never imports pxr or OpenImageIO."""

import subprocess
import sys

CORE = ["usdsprite.core.skeleton", "usdsprite.core.footage", "usdsprite.core.motion3d",
        "usdsprite.core.rigs", "usdsprite.core.projection", "usdsprite.core.keypoints",
        "usdsprite.formats.bvh"]


def test_core_does_not_import_pxr_or_oiio():
    code = ("import sys, importlib\n"
            f"for m in {CORE!r}: importlib.import_module(m)\n"
            "bad = [m for m in ('pxr', 'OpenImageIO', 'cv2') if m in sys.modules]\n"
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
