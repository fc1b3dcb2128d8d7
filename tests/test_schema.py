"""The codeless schema: registered by the USD adapter, current with its source, usable from DCCs."""

import os
import subprocess
import sys

import pytest
from pxr import Usd

import usdsprite
import usdsprite.formats.usd_schema  # noqa: F401  (registers the schema)

sys.path.insert(0, str(usdsprite.SCHEMA_DIR.parent.parent / "schemas"))
from generate import GENERATED, generate  # noqa: E402  (the developers' generator, not shipped)

APIS = ("SpriteSkeletonAPI", "SpriteFootageAPI", "SpriteRemapAPI")


@pytest.mark.parametrize("name", APIS)
def test_registered_on_import(name):
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(name)
    assert definition is not None
    assert any(p.startswith("sprite:") for p in definition.GetPropertyNames())


def test_apply_rules():
    stage = Usd.Stage.CreateInMemory()
    root = stage.DefinePrim("/Root", "SkelRoot")
    mesh = stage.DefinePrim("/Mesh", "Mesh")
    assert root.CanApplyAPI("SpriteFootageAPI")
    assert not mesh.CanApplyAPI("SpriteFootageAPI")  # apiSchemaCanOnlyApplyTo SkelRoot
    assert mesh.CanApplyAPI("SpriteRemapAPI")
    root.ApplyAPI("SpriteFootageAPI")
    fps = root.GetAttribute("sprite:footage:fps")
    assert fps.Get() == 24.0  # the schema's fallback


def test_generated_files_are_current():
    pytest.importorskip("jinja2")
    fresh = generate()
    for name in GENERATED:
        committed = (usdsprite.SCHEMA_DIR / name).read_text()
        assert fresh[name] == committed, f"{name} is stale: run python schemas/generate.py"


def test_plugin_path_route_for_dccs(tmp_path):
    """Inside a DCC, PXR_PLUGINPATH_NAME at start-up is the route; usdsprite need not be imported."""
    code = ("from pxr import Usd; import sys; "
            "sys.exit(0 if Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('SpriteRemapAPI') else 3)")
    env = dict(os.environ, PXR_PLUGINPATH_NAME=str(usdsprite.SCHEMA_DIR))
    assert subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path).returncode == 0
    env.pop("PXR_PLUGINPATH_NAME")
    assert subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path).returncode == 3


def test_registered_even_when_pxr_came_first(tmp_path):
    code = ("from pxr import Usd; s = Usd.Stage.CreateInMemory(); import usdsprite.formats.usdskel, sys; "
            "p = s.DefinePrim('/R', 'SkelRoot'); "
            "sys.exit(0 if p.CanApplyAPI('SpriteSkeletonAPI') else 3)")
    env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    assert subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path).returncode == 0
