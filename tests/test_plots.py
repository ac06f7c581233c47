"""The plots of one run and the paper's figures, on synthetic result tables (no FMUs): every
file is written, and each figure draws the columns it names, in its units (altitude = -z in
the NED frame, degrees, rpm), with its threshold lines, spans and event lines where the summary
puts them."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from orchestrator import paper_figures, plots
from orchestrator.summary import deviation_from_reference

COLUMNS = (["time", "aircraft.x", "aircraft.y", "aircraft.z", "controller.rudder_cmd",
            "aircraft.rudder", "tether.ground_force", "tether.aircraft_force", "winch.speed",
            "controller.reel_speed_ref", "controller.residual_norm",
            "controller.residual_filtered"]
           + [f"aircraft.rotor_{i}_speed" for i in range(1, 5)]
           + [f"tether.node_{k}_{a}" for k in range(1, 11) for a in "xyz"])
RPM = 60.0 / (2.0 * math.pi)
RUN_SUMMARY = {"h_min_m": 50.0, "force_setpoint_N": 700.0, "residual_threshold": 6.0,
               "detector_armed_s": 3.0, "fault": {"time_s": 6.0},
               "fault_detected_time_s": 6.5, "ground_contact_time_s": 9.5, "sim_time_s": 9.99}


def _results(spin: bool) -> np.ndarray:
    t = np.arange(0.0, 10.0, 0.01)
    res = np.zeros(len(t), dtype=[(c, float) for c in COLUMNS])
    res["time"] = t
    res["aircraft.x"], res["aircraft.y"] = 200.0 + 20.0 * np.cos(t), 60.0 * np.sin(0.5 * t)
    res["aircraft.z"] = -(110.0 + 60.0 * np.cos(0.5 * t))
    for k in range(1, 11):
        for a in "xyz":
            res[f"tether.node_{k}_{a}"] = res[f"aircraft.{a}"] * k / 11.0
    for j, column in enumerate(COLUMNS[4:12]):  # each its own curve
        res[column] = (1.0 + j) * (1.0 + 0.5 * np.sin(t + j))
    if spin:
        for i in range(1, 5):
            res[f"aircraft.rotor_{i}_speed"] = np.where(t > 6.5, 250.0 + 50.0 * i, 0.0)
    return res


@pytest.fixture
def figures(monkeypatch) -> dict[str, Figure]:
    """The figures the code saves, by file name; not rendered (their artists hold the data)."""
    saved: dict[str, Figure] = {}
    monkeypatch.setattr(plt.Figure, "savefig",
                        lambda fig, path, **kw: saved.__setitem__(Path(path).name, fig))
    return saved


def _lines(ax: Axes) -> dict[str, Line2D]:
    """The labelled lines of ``ax``, by label."""
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def _span(ax: Axes, label: str) -> tuple[float, float]:
    """(start, end) in time of the shaded span ``label``."""
    span = next(p for p in ax.patches if p.get_label() == label)
    assert isinstance(span, Rectangle)
    return span.get_x(), span.get_x() + span.get_width()


@pytest.mark.parametrize("fault, spin", [(None, False), (6.0, False), (6.0, True)])
def test_plot_run_writes_every_figure(tmp_path: Path, monkeypatch, fault, spin) -> None:
    summary = {"h_min_m": 50.0, "force_setpoint_N": 700.0,
               "fault": {"time_s": fault} if fault else None,
               "fault_detected_time_s": 6.5 if fault else None}
    labels: list[str] = []
    save = plt.Figure.savefig

    def spy(fig, path, **kw):
        labels.extend(t.get_text() for ax in fig.axes if ax.get_legend()
                      for t in ax.get_legend().get_texts())
        return save(fig, path, **kw)

    monkeypatch.setattr(plt.Figure, "savefig", spy)
    paths = plots.plot_run(_results(spin), summary, tmp_path)
    assert [p.name for p in paths] == [f"{n}.png" for n in (
        "trajectory", "altitude", "rudder", "tether_force", "reel_out_speed", "residual",
        "rotor_speeds")]
    assert all(p.stat().st_size > 0 for p in paths)
    assert "h_min (traction frame)" in labels
    assert any(s.startswith("tether at t =") for s in labels)
    assert (sum(s.startswith("fault (") for s in labels) > 0) == bool(fault)


def test_run_plots_draw_their_columns_in_their_units(tmp_path: Path, figures) -> None:
    """altitude.png is -z (NED), rudder.png in degrees, each curve the column its label names;
    h_min, F_ref and the residual threshold at the summary's values; the residual's unarmed
    span up to detector_armed_s; the fault, detection and ground contact at their times."""
    res = _results(spin=False)
    plots.plot_run(res, RUN_SUMMARY, tmp_path)
    curves = {"altitude.png": ("height (m)", {"aircraft": -res["aircraft.z"]}),
              "rudder.png": ("deflection (deg)",
                             {"commanded": np.degrees(res["controller.rudder_cmd"]),
                              "applied": np.degrees(res["aircraft.rudder"])}),
              "tether_force.png": ("force (N)",
                                   {"|F_tGS| at the winch": res["tether.ground_force"],
                                    "|F_t| at the aircraft": res["tether.aircraft_force"]}),
              "reel_out_speed.png": ("speed (m/s)",
                                     {"v_t": res["winch.speed"],
                                      "v_t_ref": res["controller.reel_speed_ref"]}),
              "residual.png": ("R_2-norm (rad/s^2)",
                               {"raw": res["controller.residual_norm"],
                                "filtered": res["controller.residual_filtered"]})}
    levels = {"altitude.png": ("h_min (traction frame)", 50.0),
              "tether_force.png": ("F_ref", 700.0), "residual.png": ("threshold", 6.0)}
    for name, (ylabel, expected) in curves.items():
        (ax,) = figures[name].axes
        lines = _lines(ax)
        for label, y in expected.items():
            assert np.array_equal(lines[label].get_xdata(), res["time"]), (name, label)
            assert np.allclose(lines[label].get_ydata(), y), (name, label)
        assert (ax.get_ylabel(), ax.get_xlabel()) == (ylabel, "time (s)")
        for label, t in (("fault", 6.0), ("detected", 6.5), ("ground contact", 9.5)):
            assert list(lines[f"{label} ({t:.2f} s)"].get_xdata()) == [t, t], (name, label)
        if name in levels:
            label, value = levels[name]
            assert list(lines[label].get_ydata()) == [value, value], name
    assert _span(figures["residual.png"].axes[0], "detector not armed yet") == (0.0, 3.0)

    plots.plot_run(res, {**RUN_SUMMARY, "fault": {"time_s": 12.0}}, tmp_path)  # not reached
    for name in curves:
        assert not any(s.startswith("fault") for s in _lines(figures[name].axes[0])), name


def test_the_trajectory_is_drawn_in_height_with_the_tether_and_the_events(tmp_path: Path,
                                                                           figures) -> None:
    """trajectory.png: the path as (x, y, -z), the tether from the ground station through its
    ten nodes to the aircraft at four instants from the start to the end, and markers where
    the aircraft was at the fault, its detection and the ground contact."""
    res = _results(spin=False)
    plots.plot_run(res, RUN_SUMMARY, tmp_path)
    ax = figures["trajectory.png"].axes[0]
    path = _lines(ax)["aircraft"].get_data_3d()
    assert all(np.array_equal(p, e) for p, e in zip(
        path, (res["aircraft.x"], res["aircraft.y"], -res["aircraft.z"]), strict=True))
    tethers = [ln.get_data_3d() for ln in ax.get_lines() if len(ln.get_data_3d()[0]) == 12]
    assert len(tethers) == 4
    for tether, i in zip(tethers, (0, 333, 666, len(res) - 1), strict=True):
        for a, drawn in zip("xyz", tether, strict=True):
            sign = -1.0 if a == "z" else 1.0
            nodes = [res[f"tether.node_{k}_{a}"][i] for k in range(1, 11)]
            assert np.allclose(drawn, sign * np.array([0.0, *nodes, res[f"aircraft.{a}"][i]]))
    markers = {c.get_label(): np.ravel(c._offsets3d) for c in ax.collections}  # data coords
    assert set(markers) == {"fault (6.00 s)", "detected (6.50 s)", "ground contact (9.50 s)",
                            "ground station"}
    for label, t in (("fault", 6.0), ("detected", 6.5), ("ground contact", 9.5)):
        at = [np.interp(t, res["time"], s * res[f"aircraft.{a}"])
              for a, s in (("x", 1.0), ("y", 1.0), ("z", -1.0))]
        assert np.allclose(markers[f"{label} ({t:.2f} s)"], at, atol=0.5), label
    assert ax.get_zlabel() == "height (m)"


def test_rotor_speeds_in_rpm_with_the_raw_speeds_after_the_detection(tmp_path: Path,
                                                                      figures) -> None:
    """rotor_speeds.png: each rotor's moving mean in rpm, the span zoomed into, and below it
    each rotor's raw speed from 0.2 s before the detection to 2 s after (with its line); a
    still run gets one panel titled so, with the axis at -100 ... 1000 rpm."""
    res = _results(spin=True)
    t = res["time"]
    plots.rotor_speeds(res, RUN_SUMMARY, tmp_path)
    top, zoom = figures["rotor_speeds.png"].axes
    window = (t >= 6.5 - 0.2) & (t <= 6.5 + 2.0)
    for i in range(1, 5):
        rpm = res[f"aircraft.rotor_{i}_speed"] * RPM
        mean = _lines(top)[f"rotor {i}, 0.5 s mean"]
        assert np.allclose(mean.get_ydata(), plots._moving_mean(t, rpm, 0.5)), i
        raw = _lines(zoom)[f"rotor {i}"]
        assert np.array_equal(raw.get_xdata(), t[window]), i
        assert np.allclose(raw.get_ydata(), rpm[window]), i
    assert top.get_ylim()[1] > 450.0 * RPM  # the fastest rotor is not cut off
    assert top.get_title() == "Rotor speeds (pairs 1/2 and 3/4 nearly overlap)"
    assert top.get_ylabel() == zoom.get_ylabel() == "speed (rpm)"
    assert _span(top, "zoomed below") == pytest.approx((6.5, 8.5))
    assert zoom.get_xlim() == (t[window][0], t[window][-1])
    assert list(_lines(zoom)["detected (6.50 s)"].get_xdata()) == [6.5, 6.5]

    plots.rotor_speeds(_results(spin=False), RUN_SUMMARY, tmp_path)
    (still,) = figures["rotor_speeds.png"].axes
    assert still.get_title() == "Rotor speeds (still for the whole run)"
    assert still.get_ylim() == (-100.0, 1000.0)


def test_a_run_with_a_reference_draws_both_and_the_distance_over_the_window(
        tmp_path: Path, figures) -> None:
    """With a reference: every plot of RUN_PLOTS, its path in trajectory.png, and reference.png
    with both altitudes (-z) and, over the comparison window from the fault, the distance and
    its parts along and across the line of sight, with the summary's average as a line."""
    ref = _results(spin=False)
    res = _results(spin=False)
    late = res["time"] >= 4.0
    res["aircraft.x"][late] += 8.0
    res["aircraft.z"][late] += 5.0  # 5 m lower
    summary = {**RUN_SUMMARY, "fault": {"time_s": 4.0}, "fault_detected_time_s": 4.5,
               "reference": "/runs/no_fault", "reference_window_s": [4.0, 8.0],
               "avg_distance_to_reference_m": 7.5, "max_distance_to_reference_m": 9.4}
    plots.plot_run(res, summary, tmp_path, reference=ref)
    assert sorted(figures) == sorted(plots.RUN_PLOTS)  # what a later run removes
    drawn = _lines(figures["trajectory.png"].axes[0])["reference run"].get_data_3d()
    assert all(np.array_equal(p, e) for p, e in zip(
        drawn, (ref["aircraft.x"], ref["aircraft.y"], -ref["aircraft.z"]), strict=True))
    top, bottom = figures["reference.png"].axes
    for label, run in (("reference", ref), ("this run", res)):
        line = _lines(top)[label]
        assert np.array_equal(line.get_xdata(), run["time"]), label
        assert np.array_equal(line.get_ydata(), -run["aircraft.z"]), label
    assert top.get_ylabel() == "height (m)" and top.get_title() == "Altitude, against no_fault"
    assert _span(top, "comparison window") == (4.0, 8.0)
    dev = deviation_from_reference(res, ref, 4.0, 4.0)
    for label, key in (("|p - p_ref|", "distance"),
                       ("along the line of sight\n(+ further out)", "radial"),
                       ("across it", "cross")):
        line = _lines(bottom)[label]
        assert np.array_equal(line.get_xdata(), dev["time"]), label
        assert np.array_equal(line.get_ydata(), dev[key]), label
    assert list(_lines(bottom)["average"].get_ydata()) == [7.5, 7.5]
    assert bottom.get_xlim() == (4.0, 8.0) and bottom.get_ylabel() == "distance (m)"
    assert bottom.get_xlabel() == "time (s), from the fault (4.00 s)"  # its line: the spine
    assert "detected (4.50 s)" in _lines(bottom) and "fault (4.00 s)" not in _lines(bottom)


def test_moving_mean() -> None:
    """A centred mean: a step's mean is half way at the step, not a window later; a constant
    stays that constant up to the ends, where the window holds fewer samples."""
    t = np.arange(0.0, 2.0, 0.01)
    y = np.where(np.arange(len(t)) % 2 == 0, 1000.0, 5000.0)
    mean = plots._moving_mean(t, y, 0.5)
    assert mean.shape == y.shape
    assert np.allclose(mean[30:-30], 3000.0, atol=50.0)
    step = plots._moving_mean(t, np.where(t >= 1.0 - 1e-9, 1000.0, 0.0), 0.5)
    assert step[100] == pytest.approx(500.0)
    assert np.all(step[t < 0.74] == 0.0) and np.allclose(step[t > 1.26], 1000.0)
    assert np.allclose(plots._moving_mean(t, np.full(len(t), 300.0), 0.5), 300.0)


PAPER_COLUMNS = (["time", "aircraft.x", "aircraft.y", "aircraft.z", "aircraft.rudder",
                  "controller.residual_filtered", "controller.residual_norm"]
                 + [f"{m}_{a}" for m in ("aircraft.surface_moment", "controller.desired_moment",
                                         "aircraft.rotor_moment") for a in "xyz"])
POINTS = {"bottom": 12.0, "ascending": 14.5, "top": 17.0, "descending": 19.5}
FAULT_POINTS = (("I", "bottom"), ("II", "ascending"), ("III", "top"), ("IV", "descending"))
AFTC_KEY, NO_AFTC_KEY = ("project", "I", "bottom", True), ("project", "I", "bottom", False)


def _paper_run(k: float) -> np.ndarray:
    """A run over 40 s whose every column is its own curve, offset by ``k`` (each run its own)."""
    t = np.arange(0.0, 40.0, 0.1)
    res = np.zeros(len(t), dtype=[(c, float) for c in PAPER_COLUMNS])
    res["time"] = t
    for j, column in enumerate(PAPER_COLUMNS[1:]):
        res[column] = k + j + np.sin(0.3 * t + j)
    res["aircraft.z"] = -(100.0 + k + 50.0 * np.cos(0.6 * t))  # NED: above the ground
    return res


@pytest.fixture
def paper(tmp_path: Path, figures) -> tuple[dict[str, Figure], np.ndarray, dict, list[dict]]:
    """draw_all on a no-failure run, a run per fault point with and without AFTC, and a table
    whose averages and maxima differ (the figures, the no-failure run, the runs, the table)."""
    ref = _paper_run(0.0)
    runs = {("project", p, name, aftc): _paper_run(1.0 + n + 4.0 * aftc)
            for n, (p, name) in enumerate(FAULT_POINTS) for aftc in (False, True)}
    table = [{"point": p, "position": name, "aftc": aftc,
              "avg_distance_m": 1.0 + n + 10.0 * (not aftc),
              "max_distance_m": 3.0 + 2.0 * n + 30.0 * (not aftc)}
             for aftc in (False, True) for n, (p, name) in enumerate(FAULT_POINTS)]
    summaries = {AFTC_KEY: {"fault_detected_time_s": 12.4, "detector_armed_s": 5.0,
                            "residual_threshold": 3.0},
                 NO_AFTC_KEY: {"fault_detected_time_s": 12.6, "detector_armed_s": 6.0,
                               "residual_threshold": 4.0}}
    paper_figures.draw_all(tmp_path, ref, runs, table, POINTS, 10.0, summaries)
    return figures, ref, runs, table


def test_paper_figures_8_10_11_draw_the_three_scenarios(paper) -> None:
    """Figs 8, 10, 11: the no-failure run and the bottom fault without and with AFTC, as the
    rudder in degrees, the altitude -z and the filtered residual; the fault's line and, in
    Fig. 11, the AFTC run's detection, threshold and the unarmed time before its arming."""
    figures, ref, runs, _ = paper
    three = {"no failure": ref, "failure without AFTC": runs[NO_AFTC_KEY],
             "failure with AFTC": runs[AFTC_KEY]}
    for name, ylabel, value in (
            ("fig08_rudder.png", "delta_r (deg)", lambda r: np.degrees(r["aircraft.rudder"])),
            ("fig10_altitude.png", "height (m)", lambda r: -r["aircraft.z"]),
            ("fig11_residual.png", "R_2-norm (rad/s^2)",
             lambda r: r["controller.residual_filtered"])):
        (ax,) = figures[name].axes
        lines = _lines(ax)
        for label, run in three.items():
            assert np.array_equal(lines[label].get_xdata(), run["time"]), (name, label)
            assert np.allclose(lines[label].get_ydata(), value(run)), (name, label)
        assert (ax.get_ylabel(), ax.get_xlabel()) == (ylabel, "time (s)")
        assert list(lines["fault (12.00 s)"].get_xdata()) == [12.0, 12.0], name
    lines = _lines(figures["fig11_residual.png"].axes[0])
    assert list(lines["detected (12.40 s)"].get_xdata()) == [12.4, 12.4]
    assert list(lines["threshold"].get_ydata()) == [3.0, 3.0]
    assert _span(figures["fig11_residual.png"].axes[0], "detector not armed yet") == (0.0, 5.0)


def test_paper_figures_9_12_draw_the_paths_in_height(paper) -> None:
    """Figs 9 and 12: the no-failure path with the bottom fault's, without AFTC in Fig. 9 and
    with it in Fig. 12, as (x, y, -z)."""
    figures, ref, runs, _ = paper
    for name, label, run in (("fig09_trajectory_no_aftc.png", "rudder failure, no AFTC",
                              runs[NO_AFTC_KEY]),
                             ("fig12_trajectory_aftc.png", "rudder failure, AFTC",
                              runs[AFTC_KEY])):
        lines = _lines(figures[name].axes[0])
        for key, r in (("no failure", ref), (label, run)):
            drawn = lines[key].get_data_3d()
            assert all(np.array_equal(d, e) for d, e in zip(
                drawn, (r["aircraft.x"], r["aircraft.y"], -r["aircraft.z"]), strict=True)), key


def test_paper_figure_13_draws_the_moments_of_the_aftc_run(paper) -> None:
    """Fig. 13: for x, y and z in turn, the AFTC run's surface, desired and rotor moments about
    that axis, from 5 s before the fault to 25 s after it."""
    figures, _, runs, _ = paper
    aftc = runs[AFTC_KEY]
    axes = figures["fig13_moments.png"].axes
    assert len(axes) == 3
    for ax, axis in zip(axes, "xyz", strict=True):
        lines = _lines(ax)
        for label, column in (("surfaces", "aircraft.surface_moment"),
                              ("desired M_d", "controller.desired_moment"),
                              ("rotors", "aircraft.rotor_moment")):
            assert np.array_equal(lines[label].get_ydata(), aftc[f"{column}_{axis}"]), (
                axis, label)
        assert ax.get_ylabel() == f"M_{axis} (N m)"
        assert ax.get_xlim() == (7.0, 37.0)


def test_paper_figures_14_15_draw_each_fault_point_without_and_with_aftc(paper) -> None:
    """Figs 14 and 15: the no-failure altitude and, per fault point, that point's run without
    AFTC (Fig. 14) or with it (Fig. 15), labelled with the point's fault time."""
    figures, ref, runs, _ = paper
    for name, aftc, title in (("fig14_altitude_no_aftc.png", False, "without AFTC"),
                              ("fig15_altitude_aftc.png", True, "with AFTC")):
        (ax,) = figures[name].axes
        lines = _lines(ax)
        assert np.array_equal(lines["no failure"].get_ydata(), -ref["aircraft.z"])
        for p, position in FAULT_POINTS:
            run = runs[("project", p, position, aftc)]
            line = lines[f"{p} {position} ({POINTS[position]:.2f} s)"]
            assert np.array_equal(line.get_ydata(), -run["aircraft.z"]), (name, p)
        assert ax.get_title().endswith(f"rudder fault {title}") and ax.get_ylabel() == (
            "height (m)")


def test_paper_figures_16_17_bar_the_table_distances_against_the_target(paper) -> None:
    """Figs 16 and 17: per fault point of the table's rows without AFTC (16) or with it (17), the
    average and the maximum distance as bars of those heights, labelled with the point, below
    the top of the axis; the 10 m target as a line; the legend names the bars, then it."""
    figures, _, _, table = paper
    for name, aftc, title in (("fig16_distance_no_aftc.png", False, "without AFTC"),
                              ("fig17_distance_aftc.png", True, "with AFTC")):
        (ax,) = figures[name].axes
        rows = [r for r in table if r["aftc"] is aftc]
        bars = {c.get_label(): c for c in ax.containers}
        for label, key in (("average", "avg_distance_m"), ("maximum", "max_distance_m")):
            heights = [b.get_height() for b in bars[label]]
            assert heights == [r[key] for r in rows], (name, label)
        for label, dx in (("average", -0.2), ("maximum", 0.2)):  # beside their tick
            centres = [b.get_x() + b.get_width() / 2 for b in bars[label]]
            assert np.allclose(centres, ax.get_xticks() + dx), (name, label)
        assert [t.get_text() for t in ax.get_xticklabels()] == [
            f"{p}\n{position}" for p, position in FAULT_POINTS]
        top = max(r[k] for r in rows for k in ("avg_distance_m", "max_distance_m"))
        assert ax.get_ylim()[1] > max(top, paper_figures.TARGET_M)
        target = _lines(ax)["project target with AFTC: at most 10 m"]
        assert list(target.get_ydata()) == [10.0, 10.0]
        assert [t.get_text() for t in ax.get_legend().get_texts()] == [
            "average", "maximum", "project target with AFTC: at most 10 m"]
        assert ax.get_title().endswith(f"(10.0 s), {title}") and ax.get_ylabel() == (
            "distance (m)")


def test_paper_figures_need_both_bottom_fault_runs(tmp_path: Path, figures) -> None:
    """Without the bottom fault's AFTC run (a failed run), draw_all draws nothing rather than
    failing after the study."""
    runs = {NO_AFTC_KEY: _paper_run(1.0)}
    paper_figures.draw_all(tmp_path, _paper_run(0.0), runs, [], POINTS, 10.0)
    assert figures == {}
