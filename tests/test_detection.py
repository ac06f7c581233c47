"""Fault detection of section 3.2: filters, residuals, eq (13) and the threshold lock.

Expected values are analytic: the sampled response of the zero-order-hold discretisation, the
rigid-body equations J^-1 (M - w x J w) solved with numpy, and eq (13) evaluated by hand.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from fmus.common.rigid_body import inertia_constants
from fmus.controller.detection import (
    DetectorParams,
    FaultDetector,
    FirstOrderLowPass,
    RateDifferentiator,
    desired_moment,
    residuals,
)

W = 3.4  # rad/s, residual filter bandwidth of section 3.2
T = 0.01  # s, control period

# Table 1 inertia (kg m^2); the product of inertia enters J as -Jxz (Stevens & Lewis convention)
JXX, JYY, JZZ, JXZ = 1.74, 0.28, 1.83, -0.02
J = np.array([[JXX, 0.0, -JXZ], [0.0, JYY, 0.0], [-JXZ, 0.0, JZZ]])
C = inertia_constants(JXX, JYY, JZZ, JXZ)


# --------------------------------------------------------------------------- low-pass filter

def test_lowpass_step_response_exact():
    """Step into w/(s + w) discretised with a ZOH: output after k samples is 1 - exp(-w k T)."""
    f = FirstOrderLowPass(W, T)
    for k in range(1, 400):
        assert f.update(1.0) == pytest.approx(1.0 - math.exp(-W * k * T), abs=1e-12)


def discrete_gain(omega: float) -> complex:
    """H(z) = (1 - a) / (z - a), a = exp(-w T), at z = exp(j omega T): from x_k to y_k."""
    a = math.exp(-W * T)
    return (1.0 - a) / (cmath.exp(1j * omega * T) - a)


@pytest.mark.parametrize("omega", [0.2, 3.4, 20.0, 100.0, 250.0])
def test_lowpass_sinusoid_matches_zoh_transfer_function(omega):
    """Steady-state response to cos(omega k T) is Re(H(e^{j omega T}) e^{j omega k T})."""
    # y[k+1] = a y[k] + (1 - a) x[k]: update(x_k) returns y_{k+1} (docstring), so the value
    # returned by the k-th call (k = 0, 1, ...) is y_{k+1}, delayed by one sample from x_k.
    f = FirstOrderLowPass(W, T)
    h = discrete_gain(omega)
    n = 3000  # transient a^n = exp(-102): gone
    outputs = [f.update(math.cos(omega * k * T)) for k in range(n)]
    for k in range(n - 200, n):
        y_next = (h * cmath.exp(1j * omega * (k + 1) * T)).real
        assert outputs[k] == pytest.approx(y_next, abs=1e-12)
    # amplitude of the steady state from the samples themselves
    tail = np.array(outputs[n - 2000:])
    t = (np.arange(n - 2000, n) + 1) * T
    basis = np.column_stack([np.cos(omega * t), np.sin(omega * t)])
    coef, *_ = np.linalg.lstsq(basis, tail, rcond=None)
    assert math.hypot(*coef) == pytest.approx(abs(h), rel=1e-9)


@pytest.mark.parametrize("omega", [0.05, 0.5, 1.0, 3.4])
def test_lowpass_gain_approaches_continuous(omega):
    """At omega T << 1 the ZOH gain matches |w / (j omega + w)| to O((w T)^2) = about 1e-3."""
    continuous = abs(W / (1j * omega + W))
    # |H_d|^2 = (1-a)^2 / ((1-a)^2 + 4 a sin^2(omega T / 2)) and (1-a)/sqrt(a) = w T (1 + O(wT^2))
    assert abs(discrete_gain(omega)) == pytest.approx(continuous, rel=(W * T) ** 2)
    f = FirstOrderLowPass(W, T)
    n = 4000 if omega > 0.1 else 40000
    outputs = np.array([f.update(math.cos(omega * k * T)) for k in range(n)])
    period = round(2.0 * math.pi / (omega * T))
    peak = np.abs(outputs[-period:]).max()
    assert peak == pytest.approx(continuous, rel=2.0 * (W * T) ** 2)


def test_lowpass_initial_value_decays():
    """With zero input the initial value decays as exp(-w k T)."""
    f = FirstOrderLowPass(W, T, initial=5.0)
    for k in range(1, 100):
        assert f.update(0.0) == pytest.approx(5.0 * math.exp(-W * k * T), rel=1e-12)


# --------------------------------------------------------------------------- differentiator

def test_differentiator_ramp_converges_to_slope():
    """Rates ramping at (2, -0.5, 7) rad/s^2 give an estimate converging to those slopes."""
    d = RateDifferentiator(30.0, T)
    slopes = (2.0, -0.5, 7.0)
    est = (0.0, 0.0, 0.0)
    history = []
    for k in range(200):
        est = d.update(tuple(0.1 + s * k * T for s in slopes))
        history.append(est)
    assert est == pytest.approx(slopes, rel=1e-9)
    # a first-order lag approaches from below without overshoot
    for e in history:
        for ei, s in zip(e, slopes, strict=True):
            assert abs(ei) <= abs(s) * (1.0 + 1e-9)
            assert ei * s >= 0.0


def test_differentiator_constant_is_zero():
    """Constant rates give a zero angular acceleration estimate at every sample."""
    d = RateDifferentiator(30.0, T)
    for _ in range(50):
        assert d.update((0.3, -1.2, 0.8)) == (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------- residuals

def true_accel(rates: np.ndarray, moment: np.ndarray) -> np.ndarray:
    """J^-1 (M - w x J w)."""
    return np.linalg.solve(J, moment - np.cross(rates, J @ rates))


def test_residuals_zero_for_true_dynamics():
    """R = 0 when M_d is the moment that produced the measured angular acceleration."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        rates = rng.uniform(-2.0, 2.0, 3)
        moment = rng.uniform(-40.0, 40.0, 3)
        accel = true_accel(rates, moment)
        res = residuals(C, tuple(rates), tuple(moment), tuple(accel))
        assert res == pytest.approx((0.0, 0.0, 0.0), abs=1e-10)


def test_residuals_detect_moment_mismatch():
    """A 5 N m yaw moment missing from M_d leaves R = -J^-1 (0, 0, 5)."""
    rates = np.array([0.4, -0.3, 1.1])
    moment = np.array([3.0, -2.0, 8.0])
    accel = true_accel(rates, moment)
    res = residuals(C, tuple(rates), tuple(moment - [0.0, 0.0, 5.0]), tuple(accel))
    assert res == pytest.approx(tuple(-np.linalg.solve(J, [0.0, 0.0, 5.0])), abs=1e-10)


def test_literal_yaw_residual_is_biased():
    """Printed + c2 r in R_z: R_z = 2 c2 q r != 0 for the true dynamics; R_x, R_y unchanged."""
    c2 = (JXX - JYY + JZZ) * JXZ / (JXX * JZZ - JXZ**2)
    rng = np.random.default_rng(8)
    for _ in range(20):
        rates = rng.uniform(0.5, 2.0, 3) * rng.choice([-1.0, 1.0], 3)
        moment = rng.uniform(-40.0, 40.0, 3)
        accel = true_accel(rates, moment)
        res = residuals(C, tuple(rates), tuple(moment), tuple(accel), literal_yaw=True)
        assert res[0] == pytest.approx(0.0, abs=1e-10)
        assert res[1] == pytest.approx(0.0, abs=1e-10)
        assert res[2] == pytest.approx(2.0 * c2 * rates[1] * rates[2], rel=1e-9)
        assert abs(res[2]) > 1e-3
    # q r = 0: no bias
    rates = np.array([0.7, 0.0, 1.5])
    res = residuals(C, tuple(rates), (1.0, 2.0, 3.0), tuple(true_accel(rates, [1.0, 2.0, 3.0])),
                    literal_yaw=True)
    assert res == pytest.approx((0.0, 0.0, 0.0), abs=1e-10)


# --------------------------------------------------------------------------- eq (13)

DERIVS = {"Cl_da": 0.30, "Cl_dr": 0.004, "Cm_de": -1.08, "Cn_da": -0.02, "Cn_dr": -0.03}


def test_desired_moment_columns():
    """Unit deflections pick the columns q S b (Cl_da, 0, Cn_da), q S c (0, Cm_de, 0), q S b (Cl_dr,
    0, Cn_dr)."""
    qbar, S, b, c = 1000.0, 0.76, 3.7, 0.22
    qsb, qsc = qbar * S * b, qbar * S * c  # 2812 and 167.2
    assert desired_moment(qbar, S, b, c, DERIVS, 1.0, 0.0, 0.0) == pytest.approx(
        (0.30 * qsb, 0.0, -0.02 * qsb), rel=1e-12, abs=1e-12)
    assert desired_moment(qbar, S, b, c, DERIVS, 0.0, 1.0, 0.0) == pytest.approx(
        (0.0, -1.08 * qsc, 0.0), rel=1e-12, abs=1e-12)
    assert desired_moment(qbar, S, b, c, DERIVS, 0.0, 0.0, 1.0) == pytest.approx(
        (0.004 * qsb, 0.0, -0.03 * qsb), rel=1e-12, abs=1e-12)
    # linear in the deflections
    combined = desired_moment(qbar, S, b, c, DERIVS, 0.1, -0.2, 0.3)
    assert combined == pytest.approx(
        ((0.03 + 0.0012) * qsb, 0.216 * qsc, (-0.002 - 0.009) * qsb), rel=1e-12)


def test_desired_moment_rudder_only():
    """q = 1000 Pa, S 0.76, b 3.7, 0.1 rad rudder: M_d = (1.1248, 0, -8.436) N m."""
    m = desired_moment(1000.0, 0.76, 3.7, 0.22, DERIVS, 0.0, 0.0, 0.1)
    assert m == pytest.approx((1.1248, 0.0, -8.436), rel=1e-12, abs=1e-12)


# --------------------------------------------------------------------------- detector

def pitch_moment_for(residual: float) -> tuple[float, float, float]:
    """With zero rates the residual is (0, c7 M_y, 0) = (0, M_y / J_yy, 0)."""
    return (0.0, residual * JYY, 0.0)


def test_flag_waits_for_arm_time():
    """A huge residual cannot raise the flag before arm_time; it rises at the first t >= arm."""
    det = FaultDetector(DetectorParams(arm_time=0.5))
    huge = pitch_moment_for(1e6)
    for k in range(50):  # t = 0 .. 0.49
        assert not det.update(k * T, C, (0.0, 0.0, 0.0), huge)
        assert det.flag_time == -1.0
    assert det.filtered > 1e5
    t_arm = 50 * T
    assert t_arm >= 0.5
    assert det.update(t_arm, C, (0.0, 0.0, 0.0), huge)
    assert det.flag_time == t_arm


def test_flag_crossing_time_and_lock():
    """Residual 2x threshold: flag at sample n = ceil(ln 2 / (w T)) = 21, then locked at 0 input."""
    p = DetectorParams(arm_time=0.0)
    det = FaultDetector(p)
    moment = pitch_moment_for(2.0 * p.threshold)
    # filtered after n samples = 2 thr (1 - exp(-w n T)) > thr  <=>  n > ln 2 / (w T) = 20.39
    n_cross = math.ceil(math.log(2.0) / (p.bandwidth * p.period))
    assert n_cross == 21
    for k in range(n_cross - 1):
        assert not det.update(k * T, C, (0.0, 0.0, 0.0), moment)
    assert det.raw == pytest.approx(20.0, rel=1e-12)
    t_flag = (n_cross - 1) * T  # the n_cross-th call
    assert det.update(t_flag, C, (0.0, 0.0, 0.0), moment)
    assert det.flag_time == t_flag
    assert t_flag == pytest.approx(math.log(2.0) / p.bandwidth, abs=p.period)
    # residual back to zero: the filtered norm decays below the threshold, the flag stays
    for k in range(n_cross, n_cross + 300):
        assert det.update(k * T, C, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert det.raw == 0.0
    assert det.filtered < 0.01 * p.threshold
    assert det.flag_time == t_flag
    # a second crossing keeps the first time (the flag time is when the fault was found)
    for k in range(n_cross + 300, n_cross + 400):
        assert det.update(k * T, C, (0.0, 0.0, 0.0), moment)
    assert det.filtered > p.threshold
    assert det.flag_time == t_flag


def test_the_detector_passes_the_printed_yaw_row_on():
    """FaultDetector.update(literal_yaw=True) computes the residuals with the printed yaw row,
    as residuals() does; the two rows differ when p q is not zero."""
    rates, moment = (0.3, 0.2, 0.1), pitch_moment_for(1.0)
    for literal in (False, True):
        det = FaultDetector(DetectorParams(arm_time=0.0))
        det.update(0.0, C, rates, moment, literal)
        accel = RateDifferentiator(DetectorParams().derivative_cutoff, T).update(rates)
        assert det.residual == pytest.approx(residuals(C, rates, moment, accel, literal),
                                             rel=1e-12, abs=1e-12)
    with_printed = FaultDetector(DetectorParams(arm_time=0.0))
    with_printed.update(0.0, C, rates, moment, True)
    det = FaultDetector(DetectorParams(arm_time=0.0))
    det.update(0.0, C, rates, moment, False)
    assert abs(with_printed.residual[2] - det.residual[2]) > 1e-6


def test_no_flag_below_threshold():
    """A constant residual of 0.9x threshold never raises the flag (its filtered value < thr)."""
    p = DetectorParams(arm_time=0.0)
    det = FaultDetector(p)
    moment = pitch_moment_for(0.9 * p.threshold)
    for k in range(1000):
        assert not det.update(k * T, C, (0.0, 0.0, 0.0), moment)
    assert det.filtered == pytest.approx(0.9 * p.threshold, rel=1e-9)


def test_a_yaw_moment_mismatch_alone_raises_the_flag():
    """A stuck rudder shows first in R_z: a yaw-only desired moment at rest gives the residual
    J^-1 (0, 0, M_z) (numpy), whose norm (R_z with the small c4 M_z in R_x) is what the filter
    sees; at twice the threshold the flag rises at sample ceil(ln 2 / (w T)) = 21."""
    p = DetectorParams(arm_time=0.0)
    det = FaultDetector(p)
    expected = np.linalg.solve(J, [0.0, 0.0, 1.0])
    moment = (0.0, 0.0, 2.0 * p.threshold / float(np.linalg.norm(expected)))
    for k in range(20):
        assert not det.update(k * T, C, (0.0, 0.0, 0.0), moment)
    assert det.residual == pytest.approx(tuple(expected * moment[2]), rel=1e-12)
    assert det.raw == pytest.approx(2.0 * p.threshold, rel=1e-12)
    assert det.update(20 * T, C, (0.0, 0.0, 0.0), moment)
