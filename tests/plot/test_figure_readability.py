"""Readability of the figures, inspected on the ``Figure`` objects (not pixels): labelled
axes with units, the hinge's geometry, time colouring, visible thresholds, legible
segment numbers. Every sample recording is re-run on its expected report, as
``cgi plot RECORDING --report sample_data/expected/STEM.json`` does."""

from __future__ import annotations

import dataclasses
import itertools
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cgi_infer.api import InferenceRun, load
from cgi_infer.core.samples import Samples

pytest.importorskip("matplotlib")

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text

from cgi_infer.plot import (
    draw_figures,
    errors_figure,
    timeline_figure,
    trajectory_figure,
)
from cgi_infer.plot.figures import run_for_plot

SAMPLE_DATA = Path(__file__).resolve().parents[2] / "sample_data"
STEMS = sorted(p.stem for p in (SAMPLE_DATA / "expected").glob("*.json"))
HINGES = ["axial_rotation", "hinge_ros1", "tongs_demo"]
#: Units a label may name, in parentheses.
UNITS = {"m", "mm", "N", "N m", "s", "deg", "rad", "m/s", "rad/s", "count"}

_RUNS: dict[str, InferenceRun] = {}


def sample_run(stem: str) -> InferenceRun:
    """The run ``cgi plot`` draws for a sample recording and its expected report."""
    if stem not in _RUNS:
        recording = next(p for p in SAMPLE_DATA.iterdir()
                         if p.stem == stem and p.suffix in (".mcap", ".bag", ".csv"))
        _RUNS[stem] = run_for_plot(load(recording), recording,
                                   SAMPLE_DATA / "expected" / f"{stem}.json")
    return _RUNS[stem]


def has_unit(label: str) -> bool:
    return any(u.strip() in UNITS for u in re.findall(r"\(([^()]+)\)", label))


def colorbar_axes(fig: Figure) -> dict[Axes, Any]:
    """The colorbar of every colorbar Axes of ``fig``, found through its mappables."""
    out: dict[Axes, Any] = {}
    for ax in fig.axes:
        for artist in itertools.chain(ax.collections, ax.images):
            bar = getattr(artist, "colorbar", None)
            if bar is not None:
                out[bar.ax] = bar
    return out


def axis_labels_problems(fig: Figure) -> Iterator[str]:
    """Every missing axis label, or label without a unit, of every Axes of ``fig``."""
    bars = colorbar_axes(fig)
    for ax in fig.axes:
        if ax in bars:
            label = bars[ax].ax.get_ylabel() if bars[ax].orientation == "vertical" \
                else bars[ax].ax.get_xlabel()
            if not has_unit(label):
                yield f"colorbar label {label!r}"
            continue
        names = ["x", "y"] + (["z"] if ax.name == "3d" else [])
        for name in names:
            label = getattr(ax, f"get_{name}label")()
            if not label and name == "x":
                # a shared x axis is labelled once, under the bottom panel
                siblings = ax.get_shared_x_axes().get_siblings(ax)
                label = next((s.get_xlabel() for s in siblings
                              if s.get_xlabel() and s.xaxis.label.get_visible()), "")
            if not label:
                yield f"{ax.get_title() or ax}: no {name} label"
            elif not has_unit(label):
                yield f"{name} label {label!r} names no unit"
        for child in ax.child_axes:  # secondary axes: the one label of their axis
            labels = [lab for lab in (child.get_xlabel(), child.get_ylabel()) if lab]
            if len(labels) != 1 or not has_unit(labels[0]):
                yield f"secondary axis labels {labels!r}"


@pytest.mark.parametrize("stem", STEMS)
def test_every_axis_of_every_figure_is_labelled_with_units(stem: str) -> None:
    run = sample_run(stem)
    figures = list(draw_figures(run, sampling_repeats=1))
    assert len(figures) == 1 + 3 * len(run.results)
    for kind, i, fig in figures:
        assert not list(axis_labels_problems(fig)), (kind, i, list(axis_labels_problems(fig)))
        # every time axis says the times are seconds since the recording's start
        if kind in ("timeline", "errors"):
            assert "time since recording start (s)" in fig.axes[-1].get_xlabel() or \
                "time since recording start (s)" in fig.axes[1].get_xlabel()


def test_timeline_labels_without_wrench_and_the_moment_truthfully() -> None:
    run = sample_run("tongs_demo")
    s = run.loaded.samples
    fig = timeline_figure(s, run.results, moment_length_m=0.25)
    ax_n = fig.axes[1]
    assert ax_n.get_ylabel() == "moment |n| (N m)"
    y = np.asarray(ax_n.lines[0].get_ydata(), dtype=np.float64)
    assert s.moment is not None
    np.testing.assert_allclose(y, np.linalg.norm(s.moment, axis=1))
    (right,) = ax_n.child_axes
    assert right.get_ylabel() == "|n| / L (N), L = 0.25 m"
    kin = Samples(s.t_ns, s.position, s.quat_xyzw, s.velocity, s.angular_velocity)
    fig = timeline_figure(kin, run.results)
    assert not list(axis_labels_problems(fig))
    assert [ax.get_ylabel() for ax in fig.axes] == ["speed |v| (m/s)",
                                                    "angular speed |ω| (rad/s)"]


# ------------------------------------------------------------------ hinge


@pytest.mark.parametrize("stem", HINGES)
def test_hinge_view_draws_axis_through_the_arc_centre_and_the_radius(stem: str) -> None:
    run = sample_run(stem)
    for seg, res in zip(run.segments, run.results, strict=True):
        if res.constraint != "axial_rotation":
            continue
        sub = run.loaded.samples.select(slice(seg.start_index, seg.end_index))
        fig = trajectory_figure(sub, res)
        ax: Any = fig.axes[0]
        lines = {ln.get_gid(): np.column_stack(ln.get_data_3d()) for ln in ax.lines
                 if ln.get_gid()}
        params = res.winner.parameters  # type: ignore[union-attr]
        d = np.asarray(params["axis_direction_world"], dtype=np.float64)
        p = np.asarray(params["axis_point_world"], dtype=np.float64)
        radius = float(params["radius"])

        def off_axis(x: np.ndarray, p: np.ndarray = p, d: np.ndarray = d) -> np.ndarray:
            rel = np.atleast_2d(x) - p
            return np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)

        axis = lines["axis"]
        assert off_axis(axis).max() < 1e-9
        # the axis spans the motion: it covers the path's axial extent and the radius
        s_path = (sub.position - p) @ d
        s_axis = np.sort((axis - p) @ d)
        assert s_axis[0] < s_path.min() and s_axis[1] > s_path.max()
        assert s_axis[1] - s_axis[0] >= radius
        # the radius: from the arc's centre (on the axis, in the body origin's circle
        # plane) to the fitted circle at a sample, exactly the reported radius long
        centre, end = lines["radius"]
        assert off_axis(centre)[0] < 1e-9
        assert abs(float(np.mean((sub.position - centre) @ d))) < 1e-9
        assert np.linalg.norm(end - centre) == pytest.approx(radius, rel=1e-12)
        mid = sub.position[len(sub) // 2]
        assert np.linalg.norm(end - mid) < 5 * res.winner.kinematic_error.max()  # type: ignore[union-attr]
        # the axis line passes through the centre, which is in its middle
        np.testing.assert_allclose(axis.mean(axis=0), centre, atol=1e-12)
        # the fitted arc lies on the circle
        arc = lines["arc"]
        np.testing.assert_allclose(np.linalg.norm(arc - centre, axis=1), radius, rtol=1e-9)


def test_hinge_radius_matches_the_report_file() -> None:
    run = sample_run("axial_rotation")
    (seg,) = run.report.segments
    res = run.results[0]
    win = res.winner
    assert win is not None
    assert float(win.parameters["radius"]) == pytest.approx(
        seg.parameters.radius, rel=1e-3)


# ------------------------------------------------------------------ time colour


@pytest.mark.parametrize("stem", ["tongs_demo", "sabre_demo"])
def test_trajectory_is_coloured_by_time_with_a_colorbar_in_seconds(stem: str) -> None:
    run = sample_run(stem)
    t0 = int(run.loaded.samples.t_ns[0])
    for _, i, fig in draw_figures(run, figures=["trajectory"]):
        assert i is not None
        bars = list(colorbar_axes(fig).values())
        assert len(bars) == 1
        (bar,) = bars
        assert re.match(r"time since recording start \(s\)", bar.ax.get_ylabel())
        seg = run.segments[i]
        t_ns = run.loaded.samples.t_ns[seg.start_index:seg.end_index]
        np.testing.assert_allclose(np.asarray(bar.mappable.get_array()), (t_ns - t0) * 1e-9,
                                   atol=1e-9)
        lo, hi = bar.mappable.get_clim()
        assert lo == pytest.approx((t_ns[0] - t0) * 1e-9)
        assert hi == pytest.approx((t_ns[-1] - t0) * 1e-9)


# ------------------------------------------------------------------ thresholds


def check_thresholds_visible(fig: Figure) -> int:
    """Every dashed threshold line lies within its Axes' y-limits, above every error
    curve, in the colour of a model's curve; returns how many were checked."""
    checked = 0
    for ax in fig.axes[:3]:
        solid = [ln for ln in ax.lines if ln.get_linestyle() == "-"]
        dashed = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
        if not solid:
            continue
        lo, hi = ax.get_ylim()
        colours = {ln.get_color() for ln in solid}
        for line in dashed:
            y = float(np.asarray(line.get_ydata())[0])
            assert lo < y < hi, (ax.get_ylabel(), y, (lo, hi))
            assert line.get_zorder() > max(ln.get_zorder() for ln in solid)
            assert line.get_color() in colours
            checked += 1
    return checked


@pytest.mark.parametrize("stem", ["tongs_demo", "sabre_demo", "fixed_point"])
def test_each_models_threshold_is_visible_over_its_error_curve(stem: str) -> None:
    run = sample_run(stem)
    for _, _, fig in draw_figures(run, figures=["errors"]):
        assert check_thresholds_visible(fig) > 0


def test_thresholds_far_from_the_errors_stay_inside_the_log_axes() -> None:
    run = sample_run("tongs_demo")
    seg, res = run.segments[0], run.results[0]
    sub = run.loaded.samples.select(slice(seg.start_index, seg.end_index))
    base = run.loaded.config.thresholds
    for factor in (1e-9, 1e6):
        scaled = {k: dataclasses.replace(v, position=v.position * factor,
                                         force=v.force * factor, moment=v.moment * factor)
                  for k, v in base.items()}
        fig = errors_figure(sub, res, scaled)
        assert check_thresholds_visible(fig) == 3 * len(res.candidates)


# ------------------------------------------------------------------ segment numbers


def number_texts(ax: Axes, n: int) -> list[Text]:
    texts = {t.get_text(): t for t in ax.texts}
    missing = [i for i in range(n) if str(i) not in texts]
    assert not missing, f"no number for segments {missing}"
    return [texts[str(i)] for i in range(n)]


def check_numbers_legible(fig: Figure, n: int) -> None:
    ax = fig.axes[0]
    numbers = number_texts(ax, n)
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    inside = ax.get_window_extent(renderer)
    boxes = []
    for text in numbers:
        assert float(text.get_fontsize()) >= 9
        patch = text.get_bbox_patch()
        assert patch is not None and patch.get_facecolor()[:3] == (1.0, 1.0, 1.0)
        box = patch.get_window_extent(renderer)
        assert inside.x0 - 1 <= box.x0 and box.x1 <= inside.x1 + 1
        assert inside.y0 - 1 <= box.y0 and box.y1 <= inside.y1 + 1
        boxes.append(box)
    for a, b in itertools.combinations(boxes, 2):
        assert not a.overlaps(b), (a, b)


@pytest.mark.parametrize("stem", ["tongs_demo", "sabre_demo", "planar"])
def test_segment_numbers_are_legible(stem: str) -> None:
    run = sample_run(stem)
    ((_, _, fig),) = draw_figures(run, figures=["timeline"])
    check_numbers_legible(fig, len(run.results))


def test_numbers_of_short_adjacent_segments_do_not_overlap() -> None:
    run = sample_run("tongs_demo")
    res = run.results[0]
    t0 = int(run.loaded.samples.t_ns[0])
    step = 400_000_000  # 0.4 s segments back to back on a 21 s recording
    many = [dataclasses.replace(res, start_ns=t0 + 10**9 + k * step,
                                end_ns=t0 + 10**9 + (k + 1) * step) for k in range(12)]
    fig = timeline_figure(run.loaded.samples, many)
    check_numbers_legible(fig, len(many))
