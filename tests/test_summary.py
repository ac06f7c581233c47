"""Distance to a reference trajectory: analytic cases for the split into radial and cross parts;
the figures of merit of a run (summarize) on synthetic columns; results.csv read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator.observers import CsvWriter, Progress
from orchestrator.results import load_results
from orchestrator.summary import (
    AWES_COLUMNS,
    deviation_from_reference,
    distance_to_reference,
    summarize,
)


def _track(t: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    out = np.zeros(len(t), dtype=[("time", float), ("aircraft.x", float), ("aircraft.y", float),
                                  ("aircraft.z", float)])
    out["time"] = t
    for i, a in enumerate("xyz"):
        out[f"aircraft.{a}"] = xyz[:, i]
    return out


def _loop(t: np.ndarray, radius: float = 70.0, rate: float = 0.5) -> np.ndarray:
    """A circle on a cone about the ground station: centre 250 m out along a 30 deg elevation
    axis (z down), in the plane perpendicular to it, so every point is equally far out."""
    axis = np.array([np.cos(np.pi / 6), 0.0, -np.sin(np.pi / 6)])
    e1 = np.array([0.0, 1.0, 0.0])
    e2 = np.cross(axis, e1)
    ang = rate * t[:, None]
    return 250.0 * axis + radius * (np.cos(ang) * e1 + np.sin(ang) * e2)


def test_radial_and_cross_parts_of_a_known_offset():
    t = np.linspace(0.0, 12.0, 1201)
    ref = _loop(t)
    los = ref / np.linalg.norm(ref, axis=1, keepdims=True)
    side = np.cross(los, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    run = ref + 3.0 * los + 4.0 * side  # 3 m further out along the tether, 4 m across
    d = deviation_from_reference(_track(t, run), _track(t, ref), 0.0, 12.0)
    np.testing.assert_allclose(d["distance"], 5.0, atol=1e-9)
    np.testing.assert_allclose(d["radial"], 3.0, atol=1e-9)
    np.testing.assert_allclose(d["cross"], 4.0, atol=1e-9)
    inward = deviation_from_reference(_track(t, ref - 2.0 * los), _track(t, ref), 0.0, 12.0)
    np.testing.assert_allclose(inward["radial"], -2.0, atol=1e-9)
    np.testing.assert_allclose(inward["cross"], 0.0, atol=1e-9)


def test_phase_lag_is_cross_and_the_average_matches():
    t = np.linspace(0.0, 12.0, 1201)
    ref, lagging = _loop(t), _loop(t, rate=0.5 * 0.96)  # 4 % slower on the same circle
    d = deviation_from_reference(_track(t, lagging), _track(t, ref), 0.0, 12.0)
    chord = 2.0 * 70.0 * np.abs(np.sin(0.5 * 0.04 * t / 2.0))
    np.testing.assert_allclose(d["distance"], chord, atol=1e-9)
    # both points equally far out: the radial part is only the chord's second-order bow
    np.testing.assert_allclose(d["radial"], -chord**2 / (2.0 * np.linalg.norm(ref, axis=1)),
                               atol=1e-9)
    np.testing.assert_allclose(d["cross"], np.sqrt(chord**2 - d["radial"] ** 2), atol=1e-9)
    avg, mx = distance_to_reference(_track(t, lagging), _track(t, ref), 0.0, 12.0)
    assert (avg, mx) == pytest.approx((chord.mean(), chord.max()))


def test_a_run_that_ended_is_held_at_its_last_position():
    t = np.linspace(0.0, 12.0, 1201)
    ref = _loop(t)
    short = t <= 6.0
    d = deviation_from_reference(_track(t[short], ref[short]), _track(t, ref), 0.0, 12.0)
    held = np.where(short, 0.0, np.linalg.norm(ref - ref[short][-1], axis=1))
    np.testing.assert_allclose(d["distance"], held, atol=1e-9)
    with pytest.raises(ValueError, match="starts after"):
        deviation_from_reference(_track(t[t > 1.0], ref[t > 1.0]), _track(t, ref), 0.0, 12.0)


def _awes_run(t: np.ndarray, **columns: np.ndarray) -> np.ndarray:
    """Recorded results with every column summarize() needs (the four rotor speeds too): the
    given ones, the others 0 (fault_time -1, the controller's value before a flag)."""
    names = dict.fromkeys([*AWES_COLUMNS, *(f"aircraft.rotor_{i}_speed" for i in range(1, 5))])
    out = np.zeros(len(t), dtype=[("time", float), *((c, float) for c in names)])
    out["time"] = t
    out["controller.fault_time"] = -1.0
    for name, values in columns.items():
        out[name] = values
    return out


def _looping_run() -> np.ndarray:
    """60 s at 100 Hz of loops of 10 s period: the aircraft at 72 + 4 cos(wt) m from the axis
    (set point 70), altitude 100 + 30 cos(wt) with a dip to about 31 m at 3 s (before the first
    loop ends), tether force 700 + 100 sin(wt) N, reel-out speed 2 + sin(wt) m/s; the flag rises
    at 40.5 s, the controller's fault_time saying 40.4567 s."""
    t = np.arange(6001) / 100.0
    wt = 2.0 * np.pi * t / 10.0
    d = 72.0 + 4.0 * np.cos(wt)
    flag = t >= 40.5
    return _awes_run(
        t, **{"controller.pos_L": d * np.cos(wt), "controller.pos_M": d * np.sin(wt),
              "controller.distance": d,
              "aircraft.z": -(100.0 + 30.0 * np.cos(wt) - 60.0 * np.exp(-((t - 3.0) / 0.3) ** 2)),
              "tether.ground_force": 700.0 + 100.0 * np.sin(wt),
              "winch.speed": 2.0 + np.sin(wt),
              "controller.fault_detected": flag.astype(float),
              "controller.fault_time": np.where(flag, 40.4567, -1.0)})


def test_loop_radius_power_and_detection_figures_of_known_loops():
    """Loops of 10 s period, fault at 40 s: the window runs from the first full loop (10 s) to
    the fault, so 2 whole loops (29.99 s of turning) of period 10 s; mean radius 72 m and rms
    error about the 70 m set point sqrt(2^2 + 4^2 / 2); the lowest altitude after the first
    loop 70 m (the dip at 3 s only in the whole-run minimum); mean power mean(F v) =
    700 * 2 + 100 / 2 W, not mean(F) mean(v) = 1400 W; detection at the controller's
    fault_time 40.4567 s (not the 40.5 s sample), a delay of 0.4567 s."""
    s = summarize(_looping_run(), radius=70.0, h_min=50.0, force_ref=700.0,
                  fault={"time_s": 40.0})
    assert s["loops_completed"] == 2
    assert s["loop_window_s"] == pytest.approx([10.0, 39.99], abs=1e-9)
    assert s["loop_period_s"] == pytest.approx(10.0, rel=1e-9)
    assert s["mean_radius_m"] == pytest.approx(72.0, abs=2e-3)
    assert s["radius_rms_error_m"] == pytest.approx(np.sqrt(4.0 + 8.0), abs=2e-3)
    assert s["min_altitude_after_first_loop_m"] == pytest.approx(70.0, abs=1e-9)
    dip = 100.0 + 30.0 * np.cos(0.6 * np.pi) - 60.0  # the altitude at 3 s
    assert s["min_altitude_m"] <= dip + 1e-9
    assert s["mean_ground_tether_force_N"] == pytest.approx(700.0, abs=0.1)
    assert s["mean_reel_out_speed_mps"] == pytest.approx(2.0, abs=1e-3)
    assert s["mean_mechanical_power_W"] == pytest.approx(1450.0, abs=0.1)
    assert s["fault_detected_time_s"] == pytest.approx(40.4567, abs=1e-12)
    assert s["detection_delay_s"] == pytest.approx(0.4567, abs=1e-12)
    assert s["false_alarm"] is False
    assert s["min_altitude_after_fault_m"] == pytest.approx(70.0, abs=1e-9)  # at 45 s and 55 s


def test_a_fault_in_the_first_loop_keeps_the_altitude_after_it():
    """A fault at 5 s, before the first loop ends (10 s): no loop figures (their window runs
    from the end of the first loop to the fault), but the lowest altitude from the end of the
    first loop to the end of the run is there, 70 m (the dip at 3 s is before it)."""
    s = summarize(_looping_run(), radius=70.0, h_min=50.0, force_ref=700.0,
                  fault={"time_s": 5.0})
    assert s["loops_completed"] == 0 and s["loop_window_s"] is None
    assert s["min_altitude_after_first_loop_m"] == pytest.approx(70.0, abs=1e-9)


def test_the_fault_sample_itself_counts_for_detection_and_altitude():
    """The lowest altitude after the fault includes the fault sample (altitude 50 + |t - 40| m:
    50 m there, 50.01 m one sample on); a flag rising on the fault sample, with no fault_time
    from the controller (-1), is a detection at 40 s with delay 0, not a false alarm."""
    t = np.arange(6001) / 100.0
    flag = t >= 40.0
    s = summarize(_awes_run(t, **{"aircraft.z": -(50.0 + np.abs(t - 40.0)),
                                  "controller.fault_detected": flag.astype(float)}),
                  radius=70.0, h_min=50.0, force_ref=700.0, fault={"time_s": 40.0})
    assert s["min_altitude_after_fault_m"] == pytest.approx(50.0, abs=1e-9)
    assert s["min_altitude_m"] == pytest.approx(50.0, abs=1e-9)
    assert s["fault_detected_time_s"] == 40.0
    assert s["false_alarm"] is False and s["detection_delay_s"] == 0.0
    assert s["loops_completed"] == 0 and s["min_altitude_after_first_loop_m"] is None


def test_rotor_speeds_in_rpm_and_residual_margins_of_their_windows():
    """Rotor 3 at 10 pi rad/s (300 rpm) until the flag at 40.5 s, 20 pi rad/s (600 rpm) from
    that sample on: 300 rpm before detection, 600 rpm over the run. The filtered residual is
    0.3 at 2 s (before the detector is armed at 5 s), 0.2 while armed, 5 from the fault at
    40 s on (the fault sample included): 0.3 before the fault, 0.2 armed, none unarmed."""
    t = np.arange(6001) / 100.0
    flag = t >= 40.5
    residual = np.where(t >= 40.0, 5.0, np.where(np.isclose(t, 2.0), 0.3, 0.2))
    run = _awes_run(t, **{"aircraft.rotor_3_speed": np.where(flag, 20.0, 10.0) * np.pi,
                          "controller.fault_detected": flag.astype(float),
                          "controller.residual_filtered": residual})
    s = summarize(run, radius=70.0, h_min=50.0, force_ref=700.0, fault={"time_s": 40.0},
                  armed_from=5.0)
    assert s["max_rotor_speed_before_detection_rpm"] == pytest.approx(300.0, rel=1e-12)
    assert s["max_rotor_speed_rpm"] == pytest.approx(600.0, rel=1e-12)
    assert s["max_residual_filtered_before_fault"] == pytest.approx(0.3, abs=1e-12)
    assert s["max_residual_filtered_armed"] == pytest.approx(0.2, abs=1e-12)
    unarmed = summarize(run, radius=70.0, h_min=50.0, force_ref=700.0, fault={"time_s": 40.0})
    assert unarmed["max_residual_filtered_armed"] is None


@pytest.mark.parametrize("n_rows", [0, 1, 3])
def test_results_csv_reads_back_every_column_of_any_length(tmp_path: Path, n_rows: int) -> None:
    """What CsvWriter streams, load_results gives back: every column by its name, the last one
    too, with its values, also for a run that recorded a single point or none."""
    columns = ["aircraft.x", "aircraft.y", "aircraft.z"]
    writer = CsvWriter(tmp_path / "results.csv")
    writer.start(columns, 0.0, 1.0)
    rows = [(0.01 * k, 1.0 + k, -2.5 * k, 100.0 - k) for k in range(n_rows)]
    for t, *values in rows:
        writer.update(t, np.array(values))
    writer.finish()
    back = load_results(tmp_path / "results.csv")
    assert back.dtype.names == ("time", *columns)
    assert len(back) == n_rows
    for i, name in enumerate(back.dtype.names):
        np.testing.assert_array_equal(back[name], [r[i] for r in rows])


def test_results_csv_holds_each_block_as_soon_as_it_is_written(tmp_path: Path) -> None:
    """CsvWriter streams: a full block is on disk while the run goes on (a run killed then, or
    an FMU that aborts the process, leaves those rows), the rest when it finishes."""
    path = tmp_path / "results.csv"
    writer = CsvWriter(path, block=2)
    writer.start(["a"], 0.0, 1.0)
    for k in range(3):
        writer.update(0.1 * k, np.array([k]))
    assert path.read_text().splitlines() == ["time,a", "0,0", "0.1,1"]
    writer.finish()
    assert path.read_text().splitlines() == ["time,a", "0,0", "0.1,1", "0.2,2"]


class _Terminal:
    """A stream that says it is a terminal and keeps what is written to it."""

    def __init__(self, tty: bool) -> None:
        self.tty, self.text = tty, ""

    def isatty(self) -> bool:
        return self.tty

    def write(self, text: str) -> None:
        self.text += text

    def flush(self) -> None:
        pass


def test_the_progress_bar_draws_on_a_terminal_only_and_ends_full(monkeypatch):
    """At most one redraw every 0.2 s of wall time, the last point drawn even within it,
    the stepping's real-time factor from the wall time since start; nothing in a log."""
    from types import SimpleNamespace

    import orchestrator.observers

    clock = iter([100.0, 100.1, 100.15, 100.5, 100.6, 200.0])  # start, one per update; start
    monkeypatch.setattr(orchestrator.observers, "time",
                        SimpleNamespace(perf_counter=lambda: next(clock)))
    term = _Terminal(tty=True)
    bar = Progress(term, width=10)
    bar.start([], 0.0, 10.0)
    for t in (1.0, 2.0, 5.0, 10.0):
        bar.update(t, np.zeros(0))
    bar.finish()
    drawn = term.text.split("\r")[1:]
    assert drawn[0] == "[#.........]    1.00 / 10.00 s ( 10.0x real time stepping)"
    assert len(drawn) == 3  # 2.0 s came 0.05 s after the first redraw
    assert drawn[1].startswith("[#####.....]    5.00 / 10.00 s ( 10.0x")
    assert drawn[2] == "[##########]   10.00 / 10.00 s ( 16.7x real time stepping)\n"
    log = _Terminal(tty=False)
    quiet = Progress(log)
    quiet.start([], 0.0, 10.0)
    quiet.update(10.0, np.zeros(0))
    quiet.finish()
    assert log.text == ""
