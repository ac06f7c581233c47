"""The plots of one run, on a synthetic result table (no FMUs): every file is written, and each
figure draws the columns it names, in its units (altitude = -z in the NED frame, degrees, rpm),
with its threshold lines, spans and event lines where the summary puts them."""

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

from orchestrator import plots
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

