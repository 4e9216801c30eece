"""The constraint type names (docs/format.md; these six never change)."""

from __future__ import annotations

#: In the order reports and tables list them.
CONSTRAINT_TYPES: tuple[str, ...] = (
    "fixed_point",
    "point_on_plane",
    "concentric_cylinder",
    "planar",
    "prismatic",
    "axial_rotation",
)
