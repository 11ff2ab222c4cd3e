"""The transcriptions, one file each, registered by :class:`Method` in one place.

====================  ==========================================================================
``projection``        the paper's Eqs. (18)-(20): knots projected onto the manifold (default)
``plain`` / ``basic`` index-1 DAE with Eq. (17) continuity (Bordalba's basic): drifts
``baumgarte``         index-1 DAE with Baumgarte's stabilised acceleration rows (alpha, beta)
``local``             tangent-space charts at the knots (Bordalba's local coordinates)
====================  ==========================================================================

Collocation states projected too (Bordalba's projected-points variant) is the projection with
``TranscriptionSettings(project_points=True)`` (``--project-points``).
"""

from __future__ import annotations

from .base import ElementContext, Method, Transcription
from .basic import Basic
from .baumgarte import Baumgarte
from .local import Local
from .projection import Projection

TRANSCRIPTIONS: dict[Method, type[Transcription]] = {
    Method.PROJECTION: Projection,
    Method.PLAIN: Basic,
    Method.BAUMGARTE: Baumgarte,
    Method.LOCAL: Local,
}


def transcription_names() -> tuple[str, ...]:
    """Every name ``Method(name)`` accepts (the CLI's choices): canonical names and aliases."""
    names = [m.value for m in TRANSCRIPTIONS]
    return tuple(names[:2] + ["basic"] + names[2:])


def transcription_for(settings) -> Transcription:
    """The registered transcription of ``settings.method``, configured by ``settings``."""
    return TRANSCRIPTIONS[settings.method](settings)


__all__ = ["TRANSCRIPTIONS", "ElementContext", "Method", "Transcription", "Basic", "Baumgarte",
           "Local", "Projection", "transcription_for", "transcription_names"]
