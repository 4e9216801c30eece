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

#: The types whose interactions move the object under a contact: every type but the null
#: model (no contact) and ``rigid`` (no motion). A recognizer finds these as segments of
#: motion in contact; the seeded chained and session demonstrations of the tests draw
#: from them.
MOVING_CONTACT_TYPES: tuple[str, ...] = tuple(c for c in CONSTRAINT_TYPES
                                              if c not in ("free", "rigid"))
