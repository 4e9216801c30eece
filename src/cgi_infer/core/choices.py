"""The names of every enumerated inference option, in a module that imports nothing
(configs are checked against them without loading scipy)."""

from __future__ import annotations

#: Fit optimizers: Levenberg-Marquardt on the residuals, or BFGS on the objective.
OPTIMIZERS = ("least_squares", "bfgs")
#: Fit losses: robust Tukey weights (a departure) or plain least squares (the paper).
LOSSES = ("tukey", "linear")
#: "sequential": the paper — friction projected out of the residual after the reaction
#: fit. "joint": friction magnitudes fitted together with the multipliers, so friction
#: the reaction fit would partly absorb is attributed to friction.
FRICTION_MODES = ("sequential", "joint")
#: Selection modes (see ``InferenceOptions.selection``).
SELECTION_MODES = ("auto", "force", "kinematics", "kinematics_threshold", "position_votes")
