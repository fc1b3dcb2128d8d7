"""The matcher: for every target frame, the source frame whose skeleton fits best.

``match(source, target, settings)`` is the whole of it; see
:mod:`usdsprite.match.matcher` for the pipeline.
"""

from usdsprite.match.matcher import RemapResult, match
from usdsprite.match.settings import MatchSettings

__all__ = ["MatchSettings", "RemapResult", "match"]
