"""usdsprite: articulated video sprites for USD pipelines.

Importing the package changes nothing global: the command line and the batch's workers tune
their own processes (:mod:`usdsprite.process`), and the codeless USD schema is registered by
the modules that use USD (:mod:`usdsprite.formats.usd_schema`). The core
(:mod:`usdsprite.core`) works on numpy arrays and never imports ``pxr``.
"""

from __future__ import annotations

from pathlib import Path

__version__ = "0.1.0"

#: The codeless schema's plugin folder (``plugInfo.json``, ``generatedSchema.usda``): put it on
#: ``PXR_PLUGINPATH_NAME`` for a DCC.
SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"
