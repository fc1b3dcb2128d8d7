"""usdsprite's codeless USD schema, registered with USD's plugin registry.

Every module that imports ``pxr`` imports this first, so the schema is known before the
first stage opens (USD's schema registry reads the plugins once, when it is first used;
a plugin registered after that is never found). Inside Maya or Houdini, whose USD has
read its plugins at start-up, put the folder on ``PXR_PLUGINPATH_NAME`` before the DCC
starts.
"""

from __future__ import annotations

from pxr import Plug

from usdsprite import SCHEMA_DIR

Plug.Registry().RegisterPlugins(str(SCHEMA_DIR))
