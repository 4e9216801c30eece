"""Per-type acceptance thresholds (paper Table 3) used by the selection step."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Thresholds:
    """Thresholds of one constraint type: position (m), force (N), moment (N m)."""

    position: float
    force: float
    moment: float


#: The paper's Table 3, the default of every shipped config.
PAPER_THRESHOLDS: dict[str, Thresholds] = {
    "fixed_point": Thresholds(position=0.0001, force=1.0, moment=0.2),
    "point_on_plane": Thresholds(position=0.0005, force=0.05, moment=0.5),
    "concentric_cylinder": Thresholds(position=0.002, force=0.02, moment=0.01),
    "planar": Thresholds(position=0.001, force=1.0, moment=0.02),
    "prismatic": Thresholds(position=0.001, force=0.1, moment=0.001),
    "axial_rotation": Thresholds(position=0.01, force=0.02, moment=0.2),
}
