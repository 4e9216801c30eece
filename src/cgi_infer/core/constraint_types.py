"""The constraint type names (docs/format.md).

The paper's six keep their names and their order; types cgi adds (issue 13) come after
them and are additive: a reader that does not know a name treats it like ``unknown``.
"""

from __future__ import annotations

#: The paper's six types (section 5), in the order reports and tables list them; the
#: paper preset's candidate set (``InferenceOptions.paper()``).
PAPER_CONSTRAINT_TYPES: tuple[str, ...] = (
    "fixed_point",
    "point_on_plane",
    "concentric_cylinder",
    "planar",
    "prismatic",
    "axial_rotation",
)

#: Types cgi adds to the paper's (a departure: docs/format.md, Constraint types): the
#: point on a line, the screw, the null model ``free`` (nothing constrains the body) and
#: ``rigid`` (nothing moves: the body pressed against a fixture). New types are appended
#: (seeded tests and tables index this tuple).
EXTENDED_CONSTRAINT_TYPES: tuple[str, ...] = (
    "point_on_line",
    "screw",
    "free",
    "rigid",
)

#: Every type, the paper's first, in the order reports and tables list them.
CONSTRAINT_TYPES: tuple[str, ...] = PAPER_CONSTRAINT_TYPES + EXTENDED_CONSTRAINT_TYPES
