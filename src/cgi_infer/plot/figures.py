"""Figures of a recording and its inference, after the paper's Figures 4c, 5 and 6.

matplotlib is an optional dependency (``pip install 'cgi-infer[plot]'``); it is imported
lazily inside the functions, and only through :class:`matplotlib.figure.Figure` (no
``pyplot``, no global backend state), so files render with the non-interactive Agg /
SVG canvases and nothing ever needs a display.

Every figure function takes plain data (``Samples``, ``SegmentResult``, thresholds) and
returns a ``Figure``; :func:`plot_run` draws the requested figures of an
:class:`~cgi_infer.api.InferenceRun` and writes them atomically as
``DIR/<stem>_<figure>[_<segment>].<fmt>``.

Times on the x axes are seconds since the recording's first sample (its stamp, float
seconds on the recording's clock, is given in the title).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cgi_infer.core.arrays import FloatArray
from cgi_infer.core.evaluate import recording_stem
from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.infer import CandidateResult, SegmentResult
from cgi_infer.core.models import MODELS
from cgi_infer.core.samples import Samples
from cgi_infer.core.thresholds import Thresholds
from cgi_infer.errors import CgiError
from cgi_infer.io.atomic import atomic_output
from cgi_infer.io.report import read_report
from cgi_infer.report import Report

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from cgi_infer.api import InferenceRun
    from cgi_infer.io.loading import LoadedRecording


#: The figure kinds, in the order ``all`` draws them.
FIGURES = ("timeline", "errors", "trajectory", "sampling")
#: Figures drawn once per segment (file names get a ``_<segment>`` suffix).
PER_SEGMENT = frozenset({"errors", "trajectory", "sampling"})
FORMATS = ("png", "svg")

#: One colour per constraint type, shared by every figure.
TYPE_COLOURS: dict[str, str] = {
    "fixed_point": "#1f77b4",
    "point_on_plane": "#ff7f0e",
    "concentric_cylinder": "#2ca02c",
    "planar": "#d62728",
    "prismatic": "#9467bd",
    "axial_rotation": "#8c564b",
    "point_on_line": "#e377c2",
    "screw": "#bcbd22",
    "unknown": "#7f7f7f",
}
_EXTRA_COLOURS = ("#e377c2", "#bcbd22", "#17becf", "#aec7e8")

INSTALL_HINT = "pip install 'cgi-infer[plot]'"


class PlotError(CgiError):
    """A plot cannot be made (bad report, bad request)."""


class MatplotlibMissingError(PlotError):
    """matplotlib (the ``plot`` extra) is not installed."""


class ReportMismatchError(PlotError):
    """The report given does not belong to the recording."""


def require_matplotlib() -> None:
    """Raise :class:`MatplotlibMissingError` (with the install hint) without matplotlib."""
    try:
        import matplotlib.figure  # noqa: F401
    except ImportError as err:
        raise MatplotlibMissingError(
            f"matplotlib is needed for plots and is not installed: {INSTALL_HINT}"
        ) from err


def _new_figure(width: float, height: float) -> Figure:
    require_matplotlib()
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def type_colour(constraint: str) -> str:
    """The colour of a constraint type (stable for types added later)."""
    if constraint in TYPE_COLOURS:
        return TYPE_COLOURS[constraint]
    return _EXTRA_COLOURS[sum(map(ord, constraint)) % len(_EXTRA_COLOURS)]


def _seconds(t_ns: NDArray[np.int64], t0_ns: int) -> FloatArray:
    """Seconds since ``t0_ns`` (exact integer difference first, then float)."""
    return (np.asarray(t_ns, dtype=np.int64) - np.int64(t0_ns)).astype(np.float64) * 1e-9


def _positive(values: FloatArray) -> FloatArray:
    """``values`` with zeros raised to a small positive floor (for log axes)."""
    v = np.asarray(values, dtype=np.float64)
    pos = v[v > 0.0]
    floor = float(pos.min()) * 0.5 if pos.size else 1e-12
    return np.maximum(v, floor)


# --------------------------------------------------------------------------- timeline


def _label_levels(centres: Sequence[float], min_gap: float, levels: int = 3) -> list[int]:
    """A vertical level (0 = top) per label at x ``centres`` (ascending) so labels closer
    than ``min_gap`` to a neighbour on the same level move down a level."""
    last: list[float] = [-np.inf] * levels
    out: list[int] = []
    for x in centres:
        level = next((k for k in range(levels) if x - last[k] >= min_gap),
                     int(np.argmin(last)))
        last[level] = x
        out.append(level)
    return out


def timeline_figure(
    samples: Samples,
    results: Sequence[SegmentResult],
    *,
    moment_length_m: float = 0.1,
    title: str = "",
) -> Figure:
    """|f| in N (top) and |n| in N m (bottom) over the recording, segments as coloured spans.

    ``samples``: the whole recording (n samples). ``results``: the inferred segments
    (their ``start_ns``/``end_ns`` and ``constraint``), numbered in order inside the top
    panel. The bottom panel's right axis reads the moment as |n| / L in N, with
    ``L = moment_length_m`` (the length the inference scales moments by). Without
    wrenches the panels show the speed |v| (m/s) and the angular speed |omega| (rad/s)
    instead. Times are seconds since the recording's first sample. The paper's
    Figure 4c.
    """
    fig = _new_figure(10.0, 5.0)
    ax_f, ax_n = fig.subplots(2, 1, sharex=True)
    t0 = int(samples.t_ns[0])
    t = _seconds(samples.t_ns, t0)
    wrench = samples.force is not None and samples.moment is not None
    if samples.force is not None and samples.moment is not None:
        top = np.linalg.norm(samples.force, axis=1)
        bottom = np.linalg.norm(samples.moment, axis=1)
        labels = ("force |f| (N)", "moment |n| (N m)")
    else:
        top = np.linalg.norm(samples.velocity, axis=1)
        bottom = np.linalg.norm(samples.angular_velocity, axis=1)
        labels = ("speed |v| (m/s)", "angular speed |ω| (rad/s)")
    ax_f.plot(t, top, color="black", lw=0.8)
    ax_n.plot(t, bottom, color="black", lw=0.8)
    ax_f.set_ylabel(labels[0])
    ax_n.set_ylabel(labels[1])
    if wrench:
        length = float(moment_length_m)
        right = ax_n.secondary_yaxis(
            "right", functions=(lambda n: n / length, lambda x: x * length)
        )
        right.set_ylabel(f"|n| / L (N), L = {length:g} m")
    ax_n.set_xlabel(f"time since recording start (s); start = {t0 * 1e-9:.3f} s")
    seen: dict[str, Any] = {}
    span_t = max(float(t[-1] - t[0]), 1e-9)
    centres = [((r.start_ns + r.end_ns) / 2 - t0) * 1e-9 for r in results]
    order = np.argsort(centres, kind="stable")
    # a number's box is about (0.075 in per digit + 0.1 in) wide at 9 pt, on ~8.5 in of axes
    gap = (0.075 * len(str(max(len(results) - 1, 0))) + 0.1) / 8.5 * span_t * 1.2
    levels = dict(zip(order.tolist(),
                      _label_levels([centres[i] for i in order], gap), strict=True))
    for i, res in enumerate(results):
        lo = (res.start_ns - t0) * 1e-9
        hi = (res.end_ns - t0) * 1e-9
        colour = type_colour(res.constraint)
        for ax in (ax_f, ax_n):
            span = ax.axvspan(lo, hi, color=colour, alpha=0.25, lw=0)
        seen.setdefault(res.constraint, span)
        ax_f.text(centres[i], 0.96 - 0.13 * levels[i], str(i),
                  transform=ax_f.get_xaxis_transform(), ha="center", va="top", fontsize=9,
                  zorder=5, clip_on=True, gid=f"segment-number-{i}",
                  bbox={"boxstyle": "round,pad=0.2", "facecolor": "white",
                        "edgecolor": colour, "alpha": 0.9})
    if seen:
        ax_f.legend(list(seen.values()), list(seen.keys()), loc="lower right",
                    bbox_to_anchor=(1.0, 1.0), ncols=len(seen), fontsize=8, frameon=False,
                    title=None, borderaxespad=0.2)
    # headroom above the curve for the segment numbers (up to three rows)
    top_max = float(np.max(top)) if top.size else 1.0
    ax_f.set_ylim(0.0, (top_max or 1.0) * 1.45)
    ax_n.set_ylim(bottom=0.0)
    ax_n.set_xlim(float(t[0]), float(t[-1]))
    fig.suptitle(title or "wrench and segments")
    return fig


# --------------------------------------------------------------------------- errors


def errors_figure(
    samples: Samples,
    result: SegmentResult,
    thresholds: Mapping[str, Thresholds],
    *,
    t0_ns: int | None = None,
    title: str = "",
) -> Figure:
    """Kinematic, force and moment errors of every candidate over one segment (log scale).

    ``samples``: the segment's samples (n, matching every candidate's per-sample arrays);
    ``thresholds[type]`` are drawn dashed in the candidate's colour, above the error
    curves and always inside the y range; ``t0_ns`` the recording's first sample, the
    time origin (default: the segment's first sample; the x label says which). The
    selected model's lines are thick.
    The paper's Figure 5.
    """
    fig = _new_figure(10.0, 8.0)
    axes = fig.subplots(3, 1, sharex=True)
    t0 = int(samples.t_ns[0]) if t0_ns is None else int(t0_ns)
    t = _seconds(samples.t_ns, t0)
    rows: list[tuple[str, str, Callable[[CandidateResult], FloatArray | None]]] = [
        ("kinematic error (m)", "position",
         lambda c: c.kinematic_error),
        ("force error (N)", "force",
         lambda c: None if c.criteria is None else c.criteria.f_error),
        ("moment error (N m)", "moment",
         lambda c: None if c.criteria is None else c.criteria.n_error),
    ]
    handles = []
    for ax, (label, key, get) in zip(axes, rows, strict=True):
        drawn = False
        limits: list[tuple[str, float]] = []
        for cand in result.candidates:
            values = get(cand)
            if values is None:
                continue
            drawn = True
            colour = type_colour(cand.constraint)
            selected = cand.constraint == result.constraint
            (line,) = ax.plot(t, _positive(values), color=colour, lw=1.6 if selected else 0.7,
                              alpha=1.0 if selected else 0.8, zorder=3 if selected else 2)
            if key == "position":
                name = cand.constraint + ("  (selected)" if selected else "")
                line.set_label(f"{name}: {int(cand.eligible.sum())} eligible")
                handles.append(line)
            limit = thresholds.get(cand.constraint)
            if limit is not None:
                limits.append((colour, float(getattr(limit, key))))
        # Thresholds above every error curve (zorder 4 > 3), each in its model's colour;
        # models sharing a threshold get interleaved dashes so every colour shows.
        for colour, value in limits:
            same = [c for c, v in limits if np.isclose(v, value, rtol=1e-9)]
            k, j = len(same), same.index(colour)
            dash = 5.0
            ax.axhline(value, color=colour, lw=1.1, zorder=4,
                       ls=(j * dash, (dash, dash * (2 * k - 1))) if k > 1 else "--")
        if drawn:
            ax.set_yscale("log")
            positive = [v for _, v in limits if v > 0.0]
            lo, hi = ax.get_ylim()
            if positive:
                # Errors far below every threshold (round-off of an exact fit) would
                # squash the interesting decades: clip 4 decades below the lowest
                # threshold; and keep every threshold inside the axes.
                lo = max(lo, min(positive) * 1e-4)
                lo = min(lo, min(positive) / 2.0)
                hi = max(hi, max(positive) * 2.0)
            ax.set_ylim(lo, hi)
        else:
            ax.text(0.5, 0.5, "no wrench data", transform=ax.transAxes, ha="center",
                    va="center", color="grey")
            ax.set_yticks([])
        ax.set_ylabel(label)
        ax.grid(True, which="major", alpha=0.3)
    if t0_ns is None:
        axes[-1].set_xlabel(f"time since segment start (s); start = {t0 * 1e-9:.3f} s")
    else:
        axes[-1].set_xlabel(f"time since recording start (s); start = {t0 * 1e-9:.3f} s")
    axes[-1].set_xlim(float(t[0]), float(t[-1]))
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8,
               title="model: eligible samples (dashed lines: its thresholds)",
               title_fontsize=8)
    fig.suptitle(title or f"errors per model; selected: {result.constraint}")
    return fig


# --------------------------------------------------------------------------- trajectory


def _orthonormal_pair(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    n = normal / np.linalg.norm(normal)
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def _hinge_points(
    point: FloatArray, direction: FloatArray, radius: float, path: FloatArray, half: float
) -> dict[str, FloatArray]:
    """The hinge's centre, axis line, radius segment and arc (see :func:`geometry_points`)."""
    d = direction
    s = (path - point) @ d
    centre = point + float(np.mean(s)) * d
    span = max(float(np.max(np.ptp(path, axis=0))) if len(path) > 1 else 0.0, radius)
    length = max(0.5 * float(np.ptp(s)) + 0.6 * span, half)
    out = {"centre": centre.reshape(1, 3),
           "line": np.stack([centre - length * d, centre + length * d])}
    rel = path - centre
    radial = rel - np.outer(rel @ d, d)
    u, v = _orthonormal_pair(d)
    k = len(path) // 2
    if radius > 0.0 and float(np.linalg.norm(radial[k])) > 0.0:
        out["radius"] = np.stack(
            [centre, centre + radius * radial[k] / np.linalg.norm(radial[k])]
        )
        angles = np.unwrap(np.arctan2(radial @ v, radial @ u))
        sweep = np.linspace(float(angles.min()), float(angles.max()), 100)
        out["arc"] = centre + radius * (np.outer(np.cos(sweep), u) + np.outer(np.sin(sweep), v))
    return out


def geometry_points(
    constraint: str, parameters: Mapping[str, Any], path: FloatArray
) -> dict[str, FloatArray]:
    """World points drawing the fitted geometry near ``path`` (n, 3).

    Returns ``{"line": (2, 3)}`` for an axis (through ``axis_point_world`` along
    ``axis_direction_world``, centred on the path's projection, as long as the path's
    extent), ``{"plane": (4, 3)}`` the corners of a patch of the plane
    ``plane_normal_world . x = plane_offset`` around the path's projection, or
    ``{"point": (1, 3)}``; empty when the parameters are missing.

    For ``axial_rotation`` with a ``radius`` (``path`` is then the body origin's): the
    ``"centre"`` (1, 3) of the arc, the foot of the body origin's circle on the axis
    (the axis point at the path's mean axial position); the ``"line"`` through it along
    the axis, at least as long as the motion's span; the ``"radius"`` (2, 3) segment
    from the centre to the fitted circle's point nearest the body origin at the middle
    sample (length ``radius`` exactly); and the fitted ``"arc"`` (m, 3) over the angles
    the motion swept.
    """
    path = np.asarray(path, dtype=np.float64)
    centre = path.mean(axis=0)
    extent = float(np.max(np.ptp(path, axis=0))) if len(path) > 1 else 0.0
    half = max(0.6 * extent, 0.05)
    if "axis_direction_world" in parameters and "axis_point_world" in parameters:
        d = np.asarray(parameters["axis_direction_world"], dtype=np.float64)
        d /= np.linalg.norm(d)
        p = np.asarray(parameters["axis_point_world"], dtype=np.float64)
        s = (path - p) @ d
        if "radius" in parameters and constraint == "axial_rotation":
            return _hinge_points(p, d, float(parameters["radius"]), path, half)
        mid = p + 0.5 * (s.min() + s.max()) * d
        length = max(0.5 * float(np.ptp(s)) + 0.2 * half, half)
        return {"line": np.stack([mid - length * d, mid + length * d])}
    if "line_direction_world" in parameters and "line_point_world" in parameters:
        d = np.asarray(parameters["line_direction_world"], dtype=np.float64)
        d /= np.linalg.norm(d)
        p = np.asarray(parameters["line_point_world"], dtype=np.float64)
        s = (path - p) @ d
        mid = p + 0.5 * (s.min() + s.max()) * d
        length = max(0.5 * float(np.ptp(s)) + 0.2 * half, half)
        return {"line": np.stack([mid - length * d, mid + length * d])}
    if "plane_normal_world" in parameters and "plane_offset" in parameters:
        nrm = np.asarray(parameters["plane_normal_world"], dtype=np.float64)
        nrm /= np.linalg.norm(nrm)
        offset = float(parameters["plane_offset"])
        foot = centre - (centre @ nrm - offset) * nrm
        u, v = _orthonormal_pair(nrm)
        rel = path - foot
        a = max(float(np.abs(rel @ u).max()) * 1.15, 0.02)
        b = max(float(np.abs(rel @ v).max()) * 1.15, 0.02)
        signs = ((-1, -1), (1, -1), (1, 1), (-1, 1))
        corners = [foot + su * a * u + sv * b * v for su, sv in signs]
        return {"plane": np.stack(corners)}
    if "point_world" in parameters:
        return {"point": np.asarray(parameters["point_world"], dtype=np.float64).reshape(1, 3)}
    return {}


def trajectory_figure(
    samples: Samples, result: SegmentResult, *, t0_ns: int | None = None, title: str = ""
) -> Figure:
    """The 3-D path of the body origin over one segment with the selected model's geometry.

    ``samples``: the segment's samples. The path is a thin line with its samples
    coloured by time (seconds since ``t0_ns``, the recording's first sample; default the
    segment's first sample), with a colorbar. An axis is drawn as a line (for a hinge
    through the arc's centre, with the radius to the body origin and the fitted arc),
    a plane as a translucent patch, a fixed point as a star, a point-on-line's line as a
    line; for ``point_on_plane``, ``concentric_cylinder`` and ``point_on_line`` the world
    path of ``point_body`` (the contact point / point on the axis) is drawn dashed. Axes
    are equal in scale.
    """
    fig = _new_figure(7.5, 6.5)
    ax = fig.add_subplot(projection="3d")
    path = np.asarray(samples.position, dtype=np.float64)
    t0 = int(samples.t_ns[0]) if t0_ns is None else int(t0_ns)
    t = _seconds(samples.t_ns, t0)
    ax.plot(path[:, 0], path[:, 1], path[:, 2], color="0.35", lw=0.7, label="body origin")
    dots = ax.scatter(path[:, 0], path[:, 1], path[:, 2], c=t, cmap="viridis", s=7,
                      depthshade=False, lw=0)
    since = "segment" if t0_ns is None else "recording"
    fig.colorbar(dots, ax=ax, shrink=0.6, pad=0.1,
                 label=f"time since {since} start (s); start = {t0 * 1e-9:.3f} s")
    ax.scatter(*path[0], color="none", edgecolor="black", marker="o", s=60, lw=1.2,
               label=f"start ({t[0]:.2f} s)", depthshade=False)
    ax.scatter(*path[-1], color="black", marker="X", s=60, label=f"end ({t[-1]:.2f} s)",
               depthshade=False)
    win = result.winner
    params: Mapping[str, Any] = {} if win is None else win.parameters
    colour = type_colour(result.constraint)
    shown = [path]
    if "point_body" in params and result.constraint in ("point_on_plane", "concentric_cylinder",
                                                        "point_on_line"):
        pb = np.asarray(params["point_body"], dtype=np.float64)
        contact = path + np.einsum("nij,j->ni", samples.rotation, pb)
        ax.plot(contact[:, 0], contact[:, 1], contact[:, 2], color=colour, lw=1.0, ls="--",
                label="point_body in world")
        shown.append(contact)
    geom = geometry_points(result.constraint, params, np.concatenate(shown))
    if "arc" in geom:
        arc = geom["arc"]
        ax.plot(arc[:, 0], arc[:, 1], arc[:, 2], color=colour, lw=1.0, ls=":",
                label="fitted circle", gid="arc")
        shown.append(arc)
    if "radius" in geom:
        seg = geom["radius"]
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=colour, lw=1.2, ls="--",
                label=f"radius {float(params['radius']) * 1e3:.1f} mm", gid="radius")
    if "centre" in geom:
        ax.scatter(*geom["centre"][0], color=colour, marker="+", s=80, depthshade=False,
                   label="arc centre")
    if "line" in geom:
        line = geom["line"]
        ax.plot(line[:, 0], line[:, 1], line[:, 2], color=colour, lw=2.0, label="fitted axis",
                gid="axis")
        shown.append(line)
    elif "plane" in geom:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        patch = Poly3DCollection([geom["plane"]], facecolor=colour, edgecolor=colour,
                                 alpha=0.25, label="fitted plane")
        ax.add_collection3d(patch)
        shown.append(geom["plane"])
    elif "point" in geom:
        ax.scatter(*geom["point"][0], color=colour, marker="*", s=150, depthshade=False,
                   label="fixed point")
        shown.append(geom["point"])
    everything = np.concatenate(shown)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    mid = 0.5 * (lo + hi)
    half = max(0.5 * float(np.max(hi - lo)), 1e-3) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or f"trajectory; selected: {result.constraint}")
    return fig


# --------------------------------------------------------------------------- sampling


@dataclass(frozen=True)
class SamplingCurve:
    """Fit error of one model against the number of fit samples (paper Figure 6).

    ``ks`` (m,) sample counts; ``contiguous`` (m,) mean kinematic error (m) over all the
    segment's samples after fitting the first k samples; ``random`` (m, repeats) the same
    after fitting k random samples, one column per draw.
    """

    constraint: str
    n_samples: int
    ks: NDArray[np.int64]
    contiguous: FloatArray
    random: FloatArray


def sample_counts(n: int, count: int = 6, minimum: int = 8) -> NDArray[np.int64]:
    """About ``count`` distinct sample counts from ``minimum`` to ``n`` on a log grid."""
    lo = min(minimum, n)
    return np.unique(np.round(np.geomspace(lo, n, count)).astype(np.int64))


def sampling_curve(
    constraint: str,
    samples: Samples,
    *,
    ks: Sequence[int] | NDArray[np.int64] | None = None,
    repeats: int = 3,
    seed: int = 0,
) -> SamplingCurve:
    """Fit ``MODELS[constraint]`` (``restarts=0``) to the first k and to k random samples
    of ``samples`` for each k, and score each fit by the mean kinematic error
    (``model.kinematic_error``) over all n samples."""
    model = MODELS[constraint]
    n = len(samples)
    grid = sample_counts(n) if ks is None else np.asarray(ks, dtype=np.int64)
    if grid.size == 0 or grid.min() < 2 or grid.max() > n:
        raise PlotError(f"sample counts must lie in 2..{n}, got {grid.tolist()}")
    full = batch_from_samples(samples)
    rng = np.random.default_rng(seed)

    def score(index: NDArray[np.intp] | slice) -> float:
        fit = fit_model(model, batch_from_samples(samples.select(index)), restarts=0,
                        rng=np.random.default_rng(seed))
        return float(np.mean(model.kinematic_error(full, fit.alpha)))

    contiguous = np.array([score(slice(0, int(k))) for k in grid])
    random = np.array(
        [[score(np.sort(rng.choice(n, size=int(k), replace=False))) for _ in range(repeats)]
         for k in grid]
    ).reshape(len(grid), repeats)
    return SamplingCurve(constraint, n, grid, contiguous, random)


def sampling_figure(curve: SamplingCurve, *, threshold: float | None = None,
                    title: str = "") -> Figure:
    """Mean fit error vs number of fit samples, contiguous vs random (log-log).

    Random draws: the median as a line, the min-max range shaded. ``threshold``: the
    type's position threshold, dashed.
    """
    fig = _new_figure(7.0, 4.5)
    ax: Axes = fig.subplots()
    ks = curve.ks.astype(np.float64)
    ax.plot(ks, _positive(curve.contiguous), "o-", color="#1f77b4",
            label="contiguous (first k samples)")
    med = _positive(np.median(curve.random, axis=1))
    ax.plot(ks, med, "s-", color="#d62728",
            label=f"random (k random samples; median of {curve.random.shape[1]})")
    ax.fill_between(ks, _positive(curve.random.min(axis=1)), _positive(curve.random.max(axis=1)),
                    color="#d62728", alpha=0.2, lw=0)
    if threshold is not None:
        ax.axhline(threshold, color="grey", ls="--", lw=1.0, label="position threshold")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("samples used in the fit, k (count)")
    ax.set_ylabel(f"mean kinematic error over all {curve.n_samples} samples (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f"fit error vs samples: {curve.constraint}")
    return fig


# --------------------------------------------------------------------------- files


def save_figure(fig: Figure, path: Path, fmt: str, dpi: int = 120) -> Path:
    """Render ``fig`` to ``path`` atomically (temporary file beside it, then rename).

    Raises :class:`OutputError` naming the file when it cannot be written.
    """
    if fmt not in FORMATS:
        raise PlotError(f"{path}: unknown figure format {fmt!r}; use {', '.join(FORMATS)}")
    path = Path(path)
    with atomic_output(path, "wb") as handle:
        fig.savefig(handle, format=fmt, dpi=dpi)
    return path


def check_report_matches(
    report: Report,
    report_path: Path,
    t_ns: NDArray[np.int64],
    recording_path: Path,
    *,
    tolerance_s: float | None = None,
) -> None:
    """Raise :class:`ReportMismatchError` unless ``report`` belongs to the recording.

    The report's ``recording`` stem must equal the recording's, and every segment must
    lie within the recording's span ``t_ns[0]..t_ns[-1]`` up to ``tolerance_s``
    (default: 10 ms or two sample periods, whichever is larger).
    """
    names = f"report {report_path} does not belong to recording {recording_path}"
    mine, theirs = recording_stem(str(recording_path)), recording_stem(report.recording)
    if mine != theirs:
        raise ReportMismatchError(f"{names}: it was made from {theirs!r}, not {mine!r}")
    t_ns = np.asarray(t_ns, dtype=np.int64)
    if tolerance_s is None:
        period = float(np.median(np.diff(t_ns))) * 1e-9 if len(t_ns) > 1 else 0.0
        tolerance_s = max(0.01, 2.0 * period)
    first, last = int(t_ns[0]) * 1e-9, int(t_ns[-1]) * 1e-9
    for i, seg in enumerate(report.segments):
        if seg.start < first - tolerance_s or seg.end > last + tolerance_s or seg.end < seg.start:
            raise ReportMismatchError(
                f"{names}: segment {i} ({seg.start:.3f}-{seg.end:.3f} s) lies outside the "
                f"recording's span {first:.3f}-{last:.3f} s"
            )


#: Report segment times are float seconds (about 0.2 us resolution at epoch stamps);
#: windows re-run from a report are widened by this much so the end samples stay in.
WINDOW_SLACK_S = 1e-6


def report_windows(report: Report) -> list[tuple[float, float]]:
    """The report's segments as inference windows ``(start_s, end_s)``."""
    return [(s.start - WINDOW_SLACK_S, s.end + WINDOW_SLACK_S) for s in report.segments]


def figure_path(
    out_dir: Path, stem: str, figure: str, fmt: str, segment: int | None = None
) -> Path:
    """``out_dir/<stem>_<figure>[_<segment>].<fmt>``."""
    suffix = "" if segment is None else f"_{segment}"
    return Path(out_dir) / f"{stem}_{figure}{suffix}.{fmt}"


def draw_figures(
    run: InferenceRun,
    *,
    figures: Sequence[str] = FIGURES,
    segment: int | None = None,
    sampling_repeats: int = 3,
) -> Iterator[tuple[str, int | None, Figure]]:
    """Draw ``figures`` of ``run`` one at a time: ``(figure, segment index or None, Figure)``.

    Per-segment figures are drawn for every segment, or only for ``segment`` (its index
    in the run). Times are seconds since the recording's first sample.
    """
    require_matplotlib()
    unknown = [f for f in figures if f not in FIGURES]
    if unknown:
        raise PlotError(f"unknown figure {unknown[0]!r}; use {', '.join(FIGURES)} or all")
    n_seg = len(run.results)
    if segment is not None and not 0 <= segment < n_seg:
        span = f"0..{n_seg - 1}" if n_seg else "none"
        raise PlotError(
            f"{run.report.recording}: no segment {segment} (segments: {span})"
        )
    samples = run.loaded.samples
    config = run.loaded.config
    t0 = int(samples.t_ns[0])
    name = Path(run.report.recording).name
    indices = range(n_seg) if segment is None else [segment]
    for figure in figures:
        if figure == "timeline":
            length = config.inference.moment_length_m or 0.1
            yield figure, None, timeline_figure(
                samples, run.results, moment_length_m=length,
                title=f"{name}: wrench and inferred segments",
            )
            continue
        for i in indices:
            seg, res = run.segments[i], run.results[i]
            sub = samples.select(slice(seg.start_index, seg.end_index))
            label = f"{name} segment {i}"
            if figure == "errors":
                fig = errors_figure(sub, res, config.thresholds, t0_ns=t0,
                                    title=f"{label}: errors per model; selected {res.constraint}")
            elif figure == "trajectory":
                fig = trajectory_figure(sub, res, t0_ns=t0,
                                        title=f"{label}: {res.constraint}")
            else:
                chosen = _sampling_model(res)
                curve = sampling_curve(chosen, sub, repeats=sampling_repeats,
                                       seed=config.inference.seed)
                limit = config.thresholds.get(chosen)
                fig = sampling_figure(
                    curve, threshold=None if limit is None else limit.position,
                    title=f"{label}: fit error vs samples ({chosen})",
                )
            yield figure, i, fig


def plot_run(
    run: InferenceRun,
    out_dir: Path,
    *,
    stem: str,
    figures: Sequence[str] = FIGURES,
    fmt: str = "png",
    dpi: int = 120,
    segment: int | None = None,
    on_written: Callable[[Path], None] | None = None,
    sampling_repeats: int = 3,
) -> list[Path]:
    """Draw ``figures`` of ``run`` into ``out_dir``; returns the paths written in order.

    Per-segment figures are drawn for every segment, or only for ``segment`` (its index
    in the run), see :func:`draw_figures`. ``on_written`` is called with each path once
    it is complete.
    """
    written: list[Path] = []
    for figure, i, fig in draw_figures(run, figures=figures, segment=segment,
                                       sampling_repeats=sampling_repeats):
        path = figure_path(out_dir, stem, figure, fmt, i)
        save_figure(fig, path, fmt, dpi)
        written.append(path)
        if on_written is not None:
            on_written(path)
    return written


def _sampling_model(result: SegmentResult) -> str:
    """The selected model, or for an ``unknown`` segment the one with most eligible samples."""
    if result.constraint in MODELS:
        return result.constraint
    best = max(result.candidates, key=lambda c: int(c.eligible.sum()))
    return best.constraint


def run_for_plot(
    loaded: LoadedRecording,
    recording: Path,
    report_path: Path | None,
    *,
    warn: Callable[[str], None] | None = None,
) -> InferenceRun:
    """The inference to plot: re-run on the report's segments (after checking the report
    belongs to ``recording``), or a fresh run without a report."""
    from cgi_infer.api import InferenceRun, run_inference

    if report_path is None:
        return run_inference(loaded, recording_name=str(recording))
    report = read_report(report_path)
    check_report_matches(report, report_path, loaded.samples.t_ns, recording)
    if not report.segments:
        return InferenceRun(report=report, loaded=loaded, segments=(), results=())
    run = run_inference(loaded, windows=report_windows(report), recording_name=str(recording))
    if warn is not None:
        ordered = sorted(report.segments, key=lambda s: s.start)
        for i, (mine, theirs) in enumerate(zip(run.results, ordered, strict=True)):
            if mine.n_samples != theirs.n_samples:
                warn(f"segment {i}: {mine.n_samples} samples here, "
                     f"{theirs.n_samples} in the report")
            if mine.constraint != theirs.constraint:
                warn(f"segment {i}: inferred {mine.constraint} now, "
                     f"{theirs.constraint} in the report")
    return run

