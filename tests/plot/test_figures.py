"""Figures of ``cgi_infer.plot``: content against independent computations, valid files.

A short simulated demonstration (a hinge, then a plane) is written as a real MCAP with
its config in a module-level tmp folder and run through the real pipeline once.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cgi_infer.api import InferenceRun, load, run_inference
from cgi_infer.core.fit import batch_from_samples, fit_model
from cgi_infer.core.models import MODELS
from cgi_infer.core.samples import Samples
from cgi_infer.core.sim.demonstration import simulate_demonstration
from cgi_infer.io.demonstrations import write_demonstration
from cgi_infer.report import Report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def write_short_demo(folder: Path, stem: str = "short", seed: int = 1) -> Path:
    """A ~9 s demonstration (axial_rotation then planar) as ``folder/<stem>.mcap`` + yaml."""
    demo = simulate_demonstration(
        ["axial_rotation", "planar"],
        np.random.default_rng(seed),
        idle_s=(0.5, 0.5),
        free_space_s=(1.0, 1.0),
        interaction_s=(2.5, 2.5),
        ft_rate_hz=240.0,
    )
    folder.mkdir(parents=True, exist_ok=True)
    return write_demonstration(demo, folder, stem, "mcap")


def check_png(path: Path, width: int, height: int) -> np.ndarray:
    """``path`` is a PNG of about ``width`` x ``height`` pixels that is not blank."""
    import matplotlib.image as mpimg

    assert path.read_bytes()[:8] == PNG_MAGIC
    image = mpimg.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    h, w = image.shape[:2]
    assert abs(w - width) <= 0.05 * width and abs(h - height) <= 0.05 * height, (w, h)
    assert float(image[..., :3].var()) > 0.0
    return image


def check_svg(path: Path) -> None:
    root = ET.parse(path).getroot()
    assert root.tag.endswith("svg")
    assert len(list(root.iter())) > 50  # something was drawn


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> InferenceRun:
    folder = tmp_path_factory.mktemp("plotdemo")
    path = write_short_demo(folder)
    return run_inference(load(path), recording_name=str(path))


def segment_samples(run: InferenceRun, i: int) -> Samples:
    seg = run.segments[i]
    return run.loaded.samples.select(slice(seg.start_index, seg.end_index))


def test_pipeline_found_both_segments(run: InferenceRun) -> None:
    assert [r.constraint for r in run.results] == ["axial_rotation", "planar"]


# ------------------------------------------------------------------ timeline


def test_timeline_shows_wrench_magnitudes_and_segment_spans(run: InferenceRun) -> None:
    pytest.importorskip("matplotlib")
    from matplotlib.patches import Polygon, Rectangle

    from cgi_infer.plot import timeline_figure

    samples = run.loaded.samples
    assert samples.force is not None and samples.moment is not None
    fig = timeline_figure(samples, run.results, moment_length_m=0.2)
    ax_f, ax_n = fig.axes[:2]
    t = (samples.t_ns - samples.t_ns[0]) / 1e9
    fx, fy = (np.asarray(a, dtype=np.float64) for a in ax_f.lines[0].get_data())
    ny = np.asarray(ax_n.lines[0].get_data()[1], dtype=np.float64)
    np.testing.assert_allclose(fx, t, atol=1e-9)
    np.testing.assert_allclose(fy, np.sqrt((samples.force**2).sum(axis=1)), rtol=1e-12)
    np.testing.assert_allclose(ny, np.sqrt((samples.moment**2).sum(axis=1)), rtol=1e-12)
    assert ax_n.get_ylabel() == "moment |n| (N m)"
    # the right axis reads the same curve as |n| / L in N
    (right,) = ax_n.child_axes
    assert right.get_ylabel() == "|n| / L (N), L = 0.2 m"
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    np.testing.assert_allclose(right.get_ylim(), np.asarray(ax_n.get_ylim()) / 0.2)
    # one span per segment in each panel, covering the segment's time range
    spans = [p for p in ax_f.patches if isinstance(p, Polygon | Rectangle)]
    assert len(spans) == len(run.results)
    for span, res in zip(spans, run.results, strict=True):
        if isinstance(span, Polygon):
            xs = np.asarray(span.get_path().vertices, dtype=np.float64)[:, 0].tolist()
        else:
            xs = [span.get_x(), span.get_x() + span.get_width()]
        assert min(xs) == pytest.approx((res.start_ns - samples.t_ns[0]) / 1e9)
        assert max(xs) == pytest.approx((res.end_ns - samples.t_ns[0]) / 1e9)
    legend = ax_f.get_legend()
    assert legend is not None
    assert [t.get_text() for t in legend.get_texts()] == ["axial_rotation", "planar"]


def test_timeline_without_wrench_shows_speeds(run: InferenceRun) -> None:
    pytest.importorskip("matplotlib")
    from cgi_infer.plot import timeline_figure

    s = run.loaded.samples
    kin = Samples(s.t_ns, s.position, s.quat_xyzw, s.velocity, s.angular_velocity)
    fig = timeline_figure(kin, run.results)
    y = np.asarray(fig.axes[0].lines[0].get_data()[1], dtype=np.float64)
    np.testing.assert_allclose(y, np.linalg.norm(s.velocity, axis=1))
    assert "v" in fig.axes[0].get_ylabel()


# ------------------------------------------------------------------ errors


def test_errors_figure_plots_every_candidate_with_thresholds(run: InferenceRun) -> None:
    pytest.importorskip("matplotlib")
    from cgi_infer.plot import errors_figure

    thresholds = run.loaded.config.thresholds
    res = run.results[0]
    fig = errors_figure(segment_samples(run, 0), res, thresholds)
    axes = fig.axes[:3]
    assert all(ax.get_yscale() == "log" for ax in axes)
    for ax, key in zip(axes, ("position", "force", "moment"), strict=True):
        solid = [ln for ln in ax.lines if ln.get_linestyle() == "-"]
        dashed = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
        assert len(solid) == len(res.candidates)
        assert sorted(float(np.asarray(ln.get_ydata())[0]) for ln in dashed) == sorted(
            getattr(thresholds[c.constraint], key) for c in res.candidates
        )
    # the per-sample kinematic errors are drawn as computed by the core
    solid = [ln for ln in axes[0].lines if ln.get_linestyle() == "-"]
    for line, cand in zip(solid, res.candidates, strict=True):
        y = np.asarray(line.get_ydata())
        positive = cand.kinematic_error > 0
        np.testing.assert_allclose(y[positive], cand.kinematic_error[positive])
    # the selected model's force error is below its threshold on most samples
    win = res.winner
    assert win is not None and win.criteria is not None
    assert np.mean(win.criteria.f_error <= thresholds[win.constraint].force) > 0.5


# ------------------------------------------------------------------ trajectory


def test_geometry_points_axis_plane_point() -> None:
    from cgi_infer.plot.figures import geometry_points

    rng = np.random.default_rng(3)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    p = np.array([0.3, -0.2, 0.1])
    p -= (p @ d) * d  # closest point to the origin, as in a report
    path = p + np.outer(np.linspace(-0.1, 0.4, 50), d) + 0.02 * rng.normal(size=(50, 3))
    line = geometry_points("axial_rotation", {"axis_direction_world": d.tolist(),
                                              "axis_point_world": p.tolist()}, path)["line"]
    # both ends on the axis, and the line spans the path's projection onto it
    for end in line:
        off = end - p
        assert np.linalg.norm(off - (off @ d) * d) < 1e-12
    s_path = (path - p) @ d
    s_line = np.sort((line - p) @ d)
    assert s_line[0] <= s_path.min() and s_line[1] >= s_path.max()

    n = np.array([0.0, 0.6, 0.8])
    plane = geometry_points("planar", {"plane_normal_world": n, "plane_offset": 0.25}, path)
    corners = plane["plane"]
    np.testing.assert_allclose(corners @ n, 0.25, atol=1e-12)
    # the patch covers the path's projection onto the plane
    centre = corners.mean(axis=0)
    half = np.abs(corners - centre).max(axis=0)
    proj = path - np.outer(path @ n - 0.25, n)
    assert np.all(np.abs(proj - centre) <= half + 1e-9)

    point = geometry_points("fixed_point", {"point_world": [1.0, 2.0, 3.0]}, path)["point"]
    np.testing.assert_array_equal(point, [[1.0, 2.0, 3.0]])
    assert geometry_points("unknown", {}, path) == {}


def test_trajectory_figure_draws_path_and_fitted_axis(run: InferenceRun) -> None:
    pytest.importorskip("matplotlib")
    from cgi_infer.plot import trajectory_figure

    sub = segment_samples(run, 0)
    res = run.results[0]
    fig = trajectory_figure(sub, res)
    ax: Any = fig.axes[0]  # an Axes3D
    path_line, axis_line = ax.lines[0], ax.lines[-1]
    xs, ys, zs = path_line.get_data_3d()
    np.testing.assert_allclose(np.column_stack([xs, ys, zs]), sub.position)
    ends = np.column_stack(axis_line.get_data_3d())
    d = np.asarray(res.winner.parameters["axis_direction_world"])  # type: ignore[union-attr]
    np.testing.assert_allclose(np.abs((ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
                                      @ d), 1.0, atol=1e-9)
    # equal scale on the three axes
    spans = [np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    np.testing.assert_allclose(spans, spans[0], rtol=1e-9)


# ------------------------------------------------------------------ sampling


def test_sample_counts_log_grid() -> None:
    from cgi_infer.plot.figures import sample_counts

    ks = sample_counts(300, count=6, minimum=8)
    assert ks[0] == 8 and ks[-1] == 300
    assert np.all(np.diff(ks) > 0)
    ratios = ks[1:] / ks[:-1]
    assert ratios.max() / ratios.min() < 1.3  # roughly geometric


def test_sampling_curve_against_direct_fits(run: InferenceRun) -> None:
    from cgi_infer.plot import sampling_curve

    sub = segment_samples(run, 1)
    n = len(sub)
    curve = sampling_curve("planar", sub, ks=[10, 40, n], repeats=2, seed=5)
    assert curve.random.shape == (3, 2)
    model = MODELS["planar"]
    full = batch_from_samples(sub)
    # an independent fit on the first 40 samples, scored on all samples
    fit = fit_model(model, batch_from_samples(sub.select(slice(0, 40))), restarts=0,
                    rng=np.random.default_rng(5))
    assert curve.contiguous[1] == pytest.approx(np.mean(model.kinematic_error(full, fit.alpha)))
    # with all samples, contiguous and random fit the same samples
    np.testing.assert_allclose(curve.random[-1], curve.contiguous[-1], rtol=1e-9)
    # the paper's Figure 6: a few samples spread over the segment beat the first few
    assert np.median(curve.random[0]) < curve.contiguous[0]
    assert np.all(curve.contiguous > 0)


# ------------------------------------------------------------------ files


def test_plot_run_writes_every_figure_as_png(run: InferenceRun, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from cgi_infer.plot import plot_run

    seen: list[Path] = []
    paths = plot_run(run, tmp_path, stem="short", fmt="png", dpi=50, on_written=seen.append,
                     sampling_repeats=1)
    names = [p.name for p in paths]
    assert names == [
        "short_timeline.png",
        "short_errors_0.png", "short_errors_1.png",
        "short_trajectory_0.png", "short_trajectory_1.png",
        "short_sampling_0.png", "short_sampling_1.png",
    ]
    assert seen == paths
    sizes = {"timeline": (10.0, 5.0), "errors": (10.0, 8.0), "trajectory": (7.5, 6.5),
             "sampling": (7.0, 4.5)}
    for p in paths:
        w, h = sizes[p.stem.split("_")[1]]
        check_png(p, int(w * 50), int(h * 50))
    assert sorted(x.name for x in tmp_path.iterdir()) == sorted(names)  # no temp files left


def test_plot_run_svg_and_one_segment(run: InferenceRun, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from cgi_infer.plot import plot_run

    paths = plot_run(run, tmp_path, stem="s", figures=["errors", "trajectory"], fmt="svg",
                     segment=1)
    assert [p.name for p in paths] == ["s_errors_1.svg", "s_trajectory_1.svg"]
    for p in paths:
        check_svg(p)


def test_plot_run_rejects_a_missing_segment(run: InferenceRun, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from cgi_infer.plot import PlotError, plot_run

    with pytest.raises(PlotError, match="no segment 7"):
        plot_run(run, tmp_path, stem="s", figures=["errors"], segment=7)
    assert list(tmp_path.iterdir()) == []


def test_save_figure_to_missing_folder_leaves_nothing(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    from cgi_infer.io.errors import OutputError
    from cgi_infer.plot import save_figure

    fig = Figure()
    fig.subplots().plot([0, 1], [1, 0])
    with pytest.raises(OutputError, match="nowhere"):
        save_figure(fig, tmp_path / "nowhere" / "f.png", "png")
    out = save_figure(fig, tmp_path / "f.png", "png", dpi=40)
    check_png(out, 256, 192)  # matplotlib's default 6.4 x 4.8 in
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]


# ------------------------------------------------------------------ report checks


def test_check_report_matches(run: InferenceRun) -> None:
    from cgi_infer.plot import ReportMismatchError, check_report_matches

    t_ns = run.loaded.samples.t_ns
    rec = Path("/data/short.mcap")
    good = Report.from_dict({**run.report.to_dict(), "recording": "elsewhere/short.mcap"})
    check_report_matches(good, Path("r.json"), t_ns, rec)

    wrong = Report.from_dict({**run.report.to_dict(), "recording": "other.mcap"})
    with pytest.raises(ReportMismatchError, match=r"r\.json.*short\.mcap.*'other'"):
        check_report_matches(wrong, Path("r.json"), t_ns, rec)

    data = run.report.to_dict()
    data["segments"][1]["end"] = float(t_ns[-1]) * 1e-9 + 5.0
    with pytest.raises(ReportMismatchError, match="segment 1"):
        check_report_matches(Report.from_dict(data), Path("r.json"), t_ns, rec)
    data["segments"][1]["end"] = float(t_ns[-1]) * 1e-9 + 0.005  # within the tolerance
    check_report_matches(Report.from_dict(data), Path("r.json"), t_ns, rec)


def test_report_windows_reproduce_the_segments(run: InferenceRun) -> None:
    """Re-running on a report's (float-second) windows selects exactly its samples."""
    from cgi_infer.plot.figures import report_windows

    again = run_inference(run.loaded, windows=report_windows(run.report))
    assert [s.start_index for s in again.segments] == [s.start_index for s in run.segments]
    assert [s.end_index for s in again.segments] == [s.end_index for s in run.segments]


def test_read_report_errors(tmp_path: Path) -> None:
    from cgi_infer.plot import ReportFileError, read_report

    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(ReportFileError, match=r"bad\.json"):
        read_report(bad)
    bad.write_text('{"segments": []}', encoding="utf-8")
    with pytest.raises(ReportFileError, match="recording"):
        read_report(bad)
    with pytest.raises(ReportFileError, match=r"missing\.json"):
        read_report(tmp_path / "missing.json")
