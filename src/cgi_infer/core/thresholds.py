"""Per-type acceptance thresholds (paper Table 3) used by the selection step."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from cgi_infer.core.errors import CoreError


@dataclass(frozen=True)
class Thresholds:
    """Thresholds of one constraint type: position (m), force (N), moment (N m)."""

    position: float
    force: float
    moment: float


#: The paper's Table 3 (its six types), the default of every shipped config.
PAPER_THRESHOLDS: dict[str, Thresholds] = {
    "fixed_point": Thresholds(position=0.0001, force=1.0, moment=0.2),
    "point_on_plane": Thresholds(position=0.0005, force=0.05, moment=0.5),
    "concentric_cylinder": Thresholds(position=0.002, force=0.02, moment=0.01),
    "planar": Thresholds(position=0.001, force=1.0, moment=0.02),
    "prismatic": Thresholds(position=0.001, force=0.1, moment=0.001),
    "axial_rotation": Thresholds(position=0.01, force=0.02, moment=0.2),
}


#: Defaults of the types cgi adds to the paper's (Table 3 has no row for them), each
#: taken from the analogous Table 3 row:
#:
#: * point_on_line: position 0.5 mm and force 0.05 N from point_on_plane (the same
#:   criterion, a body point's distance from a world set; the same point contact, whose
#:   forces the reaction explains); moment 0.02 N m from the noise-justified fixed_point
#:   row (a point contact carries no moment, so the residual moment is noise and the
#:   friction left over; 0.02 N m is planar's threshold). Point_on_plane's 0.5 N m would
#:   let a collar's or a drawer's carried moments (the simulator's 0.15 N m scale) pass
#:   as a bead's.
#: * screw: position 2 mm from concentric_cylinder (the same criterion: a body point on
#:   the axis against its place there; the hinge's 10 mm, made for the hinge's circle
#:   criterion, let a screw take a collar's turn-and-slide, 174 votes to the collar's
#:   154, and a ball joint), force and moment from axial_rotation (the screw carries the
#:   hinge's wrenches but for the axial coupling).
#: * free (the null model): its kinematic criterion is 0 by construction (no pose
#:   equations), so its position threshold is immaterial (0.5 mm, rigid's); its force and
#:   moment residuals are the whole object wrench after the weight and the friction along
#:   the motion. Force 0.05 N from point_on_plane (the smallest Table 3 force threshold but
#:   the collar's 0.02 N) and moment 0.01 N m from concentric_cylinder (the smallest but the
#:   drawer's 0.001 N m): a free object carries nothing but its weight (and its inertia,
#:   which the force model does not remove), and at the simulator's sensor noise (5 mN and
#:   0.2 mN m per axis) these are about 6 and 30 times the noise's median norm (7.7 mN,
#:   0.31 mN m),
#:   while the contacts' pushes (the simulator's 3 N and 0.15 N m scales; 0.3 N of friction)
#:   exceed them on nearly every sample. On real carries the object's inertia (0.3 kg at
#:   0.2 m/s^2 is 0.06 N) can exceed 0.05 N: the free model then fails, and the segment is
#:   reported as the best constrained model or ``unknown`` (never a contact invented).
#: * rigid: its reaction spans every wrench, so its force and moment residuals are 0 (to
#:   rounding) and those thresholds are immaterial (free's); its kinematic criterion is the
#:   body origin's 3-D distance from its place, with the turn times L = 0.1 m
#:   (``kinematic_orientation``). Position 0.5 mm (point_on_plane's; the noise-justified
#:   fixed point's): at 0.1 mm per axis and 0.5 mrad of mocap noise the criterion's 99.9th
#:   percentile is 0.41 mm (median 0.18 mm). Table 3's 10 mm (the hinge's) would admit a gentle
#:   swing; rigid can win only where its residuals are noise (its ``kinematic_support``)
#:   and, with wrenches, only in a segment that moves less than ``min_motion_m``
#:   (``core.infer``).
EXTENDED_THRESHOLDS: dict[str, Thresholds] = {
    "point_on_line": Thresholds(position=0.0005, force=0.05, moment=0.02),
    "screw": Thresholds(position=0.002, force=0.02, moment=0.2),
    "free": Thresholds(position=0.0005, force=0.05, moment=0.01),
    "rigid": Thresholds(position=0.0005, force=0.05, moment=0.01),
}

#: Every type's default: Table 3 for the paper's six, :data:`EXTENDED_THRESHOLDS` for the
#: others (a config's ``thresholds`` overrides entries of this).
DEFAULT_THRESHOLDS: dict[str, Thresholds] = {**PAPER_THRESHOLDS, **EXTENDED_THRESHOLDS}


#: Table 3 with two fixed-point thresholds re-derived for mocap of about 0.1 mm per axis:
#:
#: * position 0.5 mm (paper 0.1 mm): the fixed point's criterion is a 3-D distance whose
#:   median under 0.1 mm per-axis noise is about 0.16 mm (95th percentile about 0.3 mm),
#:   so 0.1 mm rejects most samples of a true ball joint (the paper's own fixed-point fit
#:   error, 0.77 mm on average, exceeds its threshold; it reports 75 % accuracy). 0.5 mm is
#:   point_on_plane's threshold.
#: * moment 0.02 N m (paper 0.2 N m): a ball joint carries no moment about its centre, so
#:   the residual moment is noise and friction; 0.2 N m lets a hinge's carried moments pass
#:   as a ball joint's once its position threshold admits the samples. 0.02 N m is
#:   planar's threshold.
#:
#: With these, the true type wins every seeded trial of ``tests/core/test_classification``;
#: with Table 3 one ball joint in twenty is taken for a hinge. The moment threshold
#: assumes hinges carry moments well above it (the simulator's default 0.15 N m scale):
#: in gentle interactions, where a hinge carries about 0.01 N m, a hinge also passes the
#: fixed point's criteria and half of them are taken for ball joints (docs/results.md,
#: "gentle interactions"). Thresholds stay a property of the tool and the task.
NOISE_JUSTIFIED_THRESHOLDS: dict[str, Thresholds] = {
    **DEFAULT_THRESHOLDS,
    "fixed_point": Thresholds(position=0.0005, force=1.0, moment=0.02),
}


def thresholds_for(name: str, thresholds: Mapping[str, Thresholds]) -> Thresholds | None:
    """``thresholds[name]``, or for a type the paper does not have (absent from a Table 3
    mapping) its :data:`EXTENDED_THRESHOLDS` default; None when neither has it."""
    hit = thresholds.get(name)
    return hit if hit is not None else EXTENDED_THRESHOLDS.get(name)


def required_thresholds(name: str, thresholds: Mapping[str, Thresholds]) -> Thresholds:
    """:func:`thresholds_for`, or :class:`CoreError` when type ``name`` has none."""
    limit = thresholds_for(name, thresholds)
    if limit is None:
        raise CoreError(f"no thresholds for constraint type {name!r}")
    return limit
