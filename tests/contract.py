"""The report's parameter names (``docs/format.md``, "Parameters"), copied here once for the
tests so they check the code against the public interface, not against itself."""

from __future__ import annotations

CONTRACT_PARAMETERS: dict[str, set[str]] = {
    "fixed_point": {"point_world", "point_body"},
    "point_on_plane": {"plane_normal_world", "plane_offset", "point_body"},
    "concentric_cylinder": {"axis_direction_world", "axis_point_world", "point_body"},
    "planar": {"plane_normal_world", "plane_offset", "normal_body"},
    "prismatic": {"axis_direction_world", "axis_point_world"},
    "axial_rotation": {"axis_direction_world", "axis_point_world", "radius"},
    "point_on_line": {"line_direction_world", "line_point_world", "point_body"},
    "screw": {"axis_direction_world", "axis_point_world", "pitch_m_per_rad"},
    "free": set(),
    "rigid": {"position_world", "rotation_vector_world"},
}
DIRECTION_PARAMETERS = {"plane_normal_world", "axis_direction_world", "normal_body",
                        "line_direction_world"}
