"""The constraint model library: one model per module, registered in :data:`MODELS`.

Adding a model is one module implementing :class:`ConstraintModel` and one line here.
"""

from __future__ import annotations

from cgi_infer.core.models._terms import Evaluation, PoseBatch
from cgi_infer.core.models.axial_rotation import AxialRotation
from cgi_infer.core.models.base import ConstraintModel, ReportParameters
from cgi_infer.core.models.concentric_cylinder import ConcentricCylinder
from cgi_infer.core.models.fixed_point import FixedPoint
from cgi_infer.core.models.free import Free
from cgi_infer.core.models.planar import Planar
from cgi_infer.core.models.point_on_line import PointOnLine
from cgi_infer.core.models.point_on_plane import PointOnPlane
from cgi_infer.core.models.prismatic import Prismatic
from cgi_infer.core.models.rigid import Rigid
from cgi_infer.core.models.screw import Screw

MODELS: dict[str, ConstraintModel] = {
    "fixed_point": FixedPoint(),
    "point_on_plane": PointOnPlane(),
    "concentric_cylinder": ConcentricCylinder(),
    "planar": Planar(),
    "prismatic": Prismatic(),
    "axial_rotation": AxialRotation(),
    "point_on_line": PointOnLine(),
    "screw": Screw(),
    "free": Free(),
    "rigid": Rigid(),
}

__all__ = ["MODELS", "ConstraintModel", "Evaluation", "PoseBatch", "ReportParameters"]
