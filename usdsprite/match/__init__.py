"""The matcher: for every target frame, the source frame whose skeleton fits best.

``match(source, target, settings)`` is the whole of it; see
:mod:`usdsprite.match.matcher` for the pipeline. The settings come without the matcher's
compiled kernels: ``match`` and ``RemapResult`` load numba (0.15 s) when first asked for,
so a command that only parses its options, or reads a remap, does not pay for it.
"""

from usdsprite.match.settings import MatchSettings

__all__ = ["MatchSettings", "RemapResult", "match"]


def __getattr__(name):
    if name in ("match", "RemapResult"):
        from usdsprite.match import matcher
        return getattr(matcher, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
