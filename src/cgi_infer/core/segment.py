"""Force-action recognizer: split a whole recording into constrained segments.

The paper segments with a trained recognizer (Subramani et al. 2017). The default
recognizer here needs no training; further recognizers register in
:data:`RECOGNIZERS` under the name :attr:`SegmentationParams.method` selects.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SegmentationParams:
    """Parameters of the recognizer (the ``segmentation:`` section of a tool config).

    Every field has a simple type (float/int/bool/str/None) so a YAML mapping can be
    applied field by field.

    Attributes:
        method: name of the recognizer in :data:`RECOGNIZERS`; ``"threshold"`` is the
            training-free default described in :func:`segment`.
        smoothing_s: width (s) of the moving-average window applied to the wrench
            before scoring; short, so segment boundaries move by at most half of it.
        moment_length_m: characteristic length L (m) combining force and moment in the
            contact score ``sqrt(|df|^2 + |dn / L|^2)`` (N).
        enter_threshold_n: hysteresis high threshold (N) on the contact score: a
            contact run must reach it somewhere.
        exit_threshold_n: hysteresis low threshold (N): a contact run lasts while the
            score stays above it.
        noise_factor: both thresholds are raised to at least this many times the
            estimated noise standard deviation of the smoothed score (the exit
            threshold to half of that), so noisy sensors do not invent contacts.
        gravity_compensation: estimate the weight (mass m and centre of mass c) that
            the tool carries in free space and do not count it as contact.
        gravity_mps2: magnitude of gravity (m/s^2); gravity points along world -z.
        inertia_compensation: include the translational inertia ``m a`` (a from the
            mocap velocity) in the free-space wrench model.
        min_mass_kg: a free-space weight estimate below this mass is rejected (then
            no gravity compensation is done).
        min_free_space_fraction: the free-space model must explain at least this
            fraction of the non-idle samples, else no gravity compensation is done.
        bias_removal: estimate a constant wrench bias from the idle samples (object at
            rest, tool not touching it) and do not count it as contact.
        rest_speed_mps: below this speed (m/s), with the angular speed times
            ``moment_length_m`` also below it, the object is at rest.
        min_duration_s: contact runs shorter than this (s) are dropped.
        merge_gap_s: contact runs separated by less than this (s) are merged.
        max_gap_s: a hole in the mocap time stamps longer than this (s) always splits
            a segment; segments never bridge it.
        trim_to_motion: trim each segment to its first and last moving sample.
        motion_smoothing_s: window (s) of the speed smoothing used by the motion rule
            (kinematics-only recordings) and by ``trim_to_motion``.
        ransac_iterations: random hypotheses of the free-space weight fit.
        seed: seed of the random hypotheses (reproducible segmentations).
    """

    method: str = "threshold"
    smoothing_s: float = 0.05
    moment_length_m: float = 0.1
    enter_threshold_n: float = 0.15
    exit_threshold_n: float = 0.08
    noise_factor: float = 6.0
    gravity_compensation: bool = True
    gravity_mps2: float = 9.81
    inertia_compensation: bool = True
    min_mass_kg: float = 0.005
    min_free_space_fraction: float = 0.05
    bias_removal: bool = True
    rest_speed_mps: float = 0.005
    min_duration_s: float = 0.5
    merge_gap_s: float = 0.3
    max_gap_s: float = 0.1
    trim_to_motion: bool = False
    motion_smoothing_s: float = 0.1
    ransac_iterations: int = 200
    seed: int = 0
