"""Winch of section 2.1 (fmus/winch/model.py): v_t = v_t_ref / (tau_w s + 1), dl_t/dt = v_t."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.winch.model import step

TAU = 0.16  # s, Table 1


def march(speed, reeled, speed_ref, t_end, h):
    """Steps of h up to t_end (a shorter last step if h does not divide it)."""
    n = math.floor(t_end / h + 1e-9)
    for _ in range(n):
        speed, reeled = step(speed, reeled, speed_ref, TAU, h)
    rest = t_end - n * h
    if rest > 1e-12:
        speed, reeled = step(speed, reeled, speed_ref, TAU, rest)
    return speed, reeled


def test_step_response_reaches_63_percent_at_tau():
    """From rest, a reference step is 1 - 1/e = 63.2 % reached after one time constant."""
    v_ref = 2.5
    speed, _ = march(0.0, 0.0, v_ref, TAU, 0.01)
    assert speed / v_ref == pytest.approx(1.0 - math.exp(-1.0), rel=1e-12)
    assert speed / v_ref == pytest.approx(0.632, abs=5e-4)
    # and it has settled to within 0.7 % after 5 tau (e^-5)
    speed, _ = march(0.0, 0.0, v_ref, 5 * TAU, 0.01)
    assert speed / v_ref == pytest.approx(1.0 - math.exp(-5.0), rel=1e-12)


def test_speed_obeys_the_first_order_ode():
    """Finite differences of the computed speed satisfy tau dv/dt + v = v_ref along the response."""
    v_ref, v0 = -1.0, 1.5  # reel in from a reel-out speed
    h = 1e-5
    for t in (0.05, 0.16, 0.4):
        v_minus, _ = march(v0, 0.0, v_ref, t - h, 0.01)
        v_plus, _ = march(v0, 0.0, v_ref, t + h, 0.01)
        v_mid, _ = march(v0, 0.0, v_ref, t, 0.01)
        dv_dt = (v_plus - v_minus) / (2 * h)
        assert TAU * dv_dt + v_mid == pytest.approx(v_ref, abs=1e-6)


@pytest.mark.parametrize("t_end", [0.16, 1.0])
def test_result_independent_of_step_size(t_end):
    """With the reference held, the speed and length at a time do not depend on the step size."""
    v0, v_ref = 0.3, 2.0
    results = [march(v0, 0.0, v_ref, t_end, h) for h in (0.01, 0.02, 0.16)]
    for speed, reeled in results[1:]:
        assert speed == pytest.approx(results[0][0], rel=1e-12, abs=1e-14)
        assert reeled == pytest.approx(results[0][1], rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("v0", [0.0, 1.5])
def test_reeled_length_integrates_the_speed(v0):
    """The reeled-out length is the time integral of v_t: analytic and trapezoidal integrals."""
    v_ref, t_end = 2.0, 1.0
    # analytic: v(t) = v_ref + (v0 - v_ref) e^{-t/tau}; integral from 0 to t
    analytic = v_ref * t_end + (v0 - v_ref) * TAU * (1.0 - math.exp(-t_end / TAU))
    if v0 == 0.0:
        assert analytic == pytest.approx(v_ref * (t_end - TAU * (1.0 - math.exp(-t_end / TAU))))
    _, reeled = march(v0, 0.0, v_ref, t_end, 0.01)
    assert reeled == pytest.approx(analytic, rel=1e-12)
    # independent of the closed form: trapezoidal integral of the computed speed on a fine grid
    h = 1e-4
    speeds = [v0]
    speed, length = v0, 0.0
    for _ in range(round(t_end / h)):
        speed, length = step(speed, length, v_ref, TAU, h)
        speeds.append(speed)
    trapezoid = float(np.sum(0.5 * (np.array(speeds[1:]) + np.array(speeds[:-1]))) * h)
    # trapezoid error <= t h^2 max|v''| / 12 = 1 * 1e-8 * (2 / 0.16^2) / 12 ~ 7e-8 m
    assert length == pytest.approx(trapezoid, abs=2e-7)
    assert length == pytest.approx(reeled, rel=1e-10)


def test_piecewise_constant_reference_is_exact_on_aligned_steps():
    """A reference that changes at t = 0.32 s gives the same history for any aligned step."""
    def run(h):
        speed, reeled = march(0.0, 0.0, 2.0, 0.32, h)
        return march(speed, reeled, -1.0, 0.64, h)

    fine, coarse = run(0.01), run(0.32)
    assert coarse[0] == pytest.approx(fine[0], rel=1e-12)
    assert coarse[1] == pytest.approx(fine[1], rel=1e-12)
    # after the reversal the speed heads to -1 m/s: v(0.96) = -1 + (v(0.32) + 1) e^{-0.64/tau}
    v_switch = 2.0 * (1.0 - math.exp(-0.32 / TAU))
    assert fine[0] == pytest.approx(-1.0 + (v_switch + 1.0) * math.exp(-0.64 / TAU), rel=1e-12)


@pytest.mark.parametrize("h", [0.003, 0.05])
def test_the_fmu_steps_by_the_communication_step_it_is_given(h: float) -> None:
    """Through the FMU class, one doStep of h (off the 10 ms default) from rest to a reference
    step: the exact response v = v_ref (1 - e^(-h/tau)), l = v_ref (h - tau (1 - e^(-h/tau)))."""
    from fmus.winch.fmu import Winch

    fmu = Winch(instance_name="w", resources=None)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    fmu.speed_ref = 2.0
    assert fmu.do_step(0.0, h)
    decay = math.exp(-h / TAU)
    assert fmu.speed == pytest.approx(2.0 * (1.0 - decay), rel=1e-12)
    assert fmu.reeled_out == pytest.approx(2.0 * (h - TAU * (1.0 - decay)), rel=1e-9)


def test_the_fmu_refreshes_its_outputs_from_a_parameter_set_in_initialization_mode() -> None:
    """In initialization mode a get computes the outputs from the values set so far (the
    master iterates connected values to a fixed point before the first step)."""
    from fmus.winch.fmu import Winch

    fmu = Winch(instance_name="w", resources=None)
    vr = {v.name: v.value_reference for v in fmu.vars.values()}
    fmu.enter_initialization_mode()
    fmu.set_real([vr["initial_speed"]], [1.5])
    assert fmu.get_real([vr["speed"], vr["reeled_out"]]) == [1.5, 0.0]
