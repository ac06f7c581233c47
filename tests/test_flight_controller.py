"""The flight controller's laws (section 3.1): signs checked against the physics they act on."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fmus.aircraft.model import air_data
from fmus.common.aero import AeroData
from fmus.controller.flight_controller import (
    ControllerParams,
    FlightController,
    Measurements,
    velocity_from_air_data,
)

# on the traction frame's circle, flying across the wind (frame A: X downwind, Z down)
FLIGHT = Measurements(position=(150.0, 0.0, -120.0), velocity=(0.0, 30.0, 0.0),
                      rates=(0.0, 0.0, 0.0), airspeed=35.0, alpha=0.1, beta=0.0,
                      ground_force=700.0)


@pytest.fixture
def controller(rotor_tables) -> FlightController:
    return FlightController(ControllerParams(), AeroData.load(), rotor_tables)


def test_the_winch_reels_out_faster_the_harder_the_tether_pulls(controller):
    """Above the set force the reference reel-out speed is positive (paying out eases the
    pull), below it negative, zero at it, and proportional to the difference (a P law)."""
    ref = {f: controller.update(0.0, replace(FLIGHT, ground_force=f)).reel_speed_ref
           for f in (500.0, 700.0, 800.0, 900.0)}
    assert ref[900.0] > 0.0 > ref[500.0] and ref[700.0] == 0.0
    assert ref[900.0] - ref[800.0] == pytest.approx(ref[800.0] - ref[700.0])


def test_the_rudder_yaws_the_aircraft_towards_the_guidance_rate(controller):
    """Whatever the yaw rate, the rudder's yaw moment C_n,dr delta_r has the sign of
    r_ref - r: it turns the aircraft towards the rate the orbit guidance asks for."""
    controller.update(0.0, FLIGHT)
    r_ref = controller.guidance.r_ref
    cn_dr = AeroData.load().derivative("Cn_dr", FLIGHT.alpha)
    for dr in (-0.3, -0.05, 0.05, 0.3):
        out = controller.update(0.01, replace(FLIGHT, rates=(0.0, 0.0, r_ref + dr)))
        assert controller.guidance.r_ref == pytest.approx(r_ref)  # from position and velocity
        assert cn_dr * out.rudder * (-dr) > 0.0, (dr, out.rudder)


def test_the_velocity_the_rotor_limits_use_has_the_measured_air_data():
    """velocity_from_air_data inverts the aircraft's air_data: V, alpha and beta come back."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        va, alpha, beta = rng.uniform(5.0, 50.0), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)
        back = air_data(velocity_from_air_data(va, alpha, beta))
        assert back == pytest.approx((va, alpha, beta), rel=1e-12, abs=1e-12)
    assert velocity_from_air_data(10.0, 0.0, math.pi / 6) == pytest.approx((
        10.0 * math.cos(math.pi / 6), 5.0, 0.0))


def test_the_rotor_limits_are_the_tables_at_the_measured_hub_velocities(controller):
    """T_i,max at Omega_max for a measured (V, alpha, beta) and rates: the table values at the
    hub velocities of the body velocity those air data came from (eq 1)."""
    from fmus.common.rotor import hub_velocities

    v_rel, rates, h = (30.0, 5.0, 8.0), (0.2, -0.1, 0.4), 100.0
    va, alpha, beta = air_data(v_rel)
    m = replace(FLIGHT, airspeed=va, alpha=alpha, beta=beta, rates=rates)
    t_max, _ = controller.rotor_limits(m, h, 1.1)
    om = np.full(4, controller.p.omega_max)
    expected, _ = controller.tables.lookup(hub_velocities(v_rel, rates, controller.p.layout),
                                           om, h)
    assert t_max == pytest.approx(expected, rel=1e-12)


def _recovering(controller: FlightController, m: Measurements):
    """The commands of one sample with the fault flag up (as after a detection)."""
    controller.detector.flag = True
    return controller.update(40.0, m)


def test_after_detection_the_rotors_take_the_surfaces_moment(controller):
    """Section 3.3: with the flag up every surface command is zero and the rotors, still before
    it, spin within [Omega_min, Omega_max] with a yaw moment of the sign of M_d,z, the moment
    the rudder law asks for (both signs of the rudder's demand)."""
    p = controller.p
    controller.update(0.0, FLIGHT)
    r_ref = controller.guidance.r_ref
    for dr in (-0.05, 0.05):
        m = replace(FLIGHT, rates=(0.0, 0.0, r_ref + dr))
        nominal = FlightController(p, controller.aero, controller.tables).update(0.0, m)
        assert nominal.rotors == (0.0, 0.0, 0.0, 0.0) and nominal.rudder != 0.0
        out = _recovering(FlightController(p, controller.aero, controller.tables), m)
        assert (out.aileron, out.elevator, out.rudder) == (0.0, 0.0, 0.0)
        assert out.desired_moment == pytest.approx(nominal.desired_moment, rel=1e-12)
        assert all(p.omega_min * (1 - 1e-9) <= w <= p.omega_max * (1 + 1e-9)
                   for w in out.rotors)
        assert out.rotor_moment[2] * out.desired_moment[2] > 0.0, dr
        assert out.saturation_case in (1, 2, 3)


def test_recovery_options_keep_the_trim_or_stay_off(controller, rotor_tables):
    """zero_elevator_on_recovery=false keeps the elevator at its trim after detection;
    aftc_enabled=false leaves the nominal law running (rotors still) with the flag up."""
    aero = controller.aero
    kept = _recovering(FlightController(replace(controller.p, zero_elevator_on_recovery=False),
                                        aero, rotor_tables), FLIGHT)
    assert kept.elevator == controller.p.elevator_trim and kept.rudder == 0.0
    assert any(w > 0.0 for w in kept.rotors)
    off = FlightController(replace(controller.p, aftc_enabled=False), aero, rotor_tables)
    out = _recovering(off, FLIGHT)
    nominal = FlightController(controller.p, aero, rotor_tables).update(40.0, FLIGHT)
    assert (out.rotors, out.rudder, out.elevator) == (
        (0.0, 0.0, 0.0, 0.0), nominal.rudder, controller.p.elevator_trim)


def test_the_gains_and_limits_have_their_size(controller):
    """The winch law's slope is K_winch (m/s per N); the rudder stays within its limit at
    any yaw-rate error and is K_r (r_ref - r) inside it; eq (13) uses the density at the
    altitude -z (frame A, Z down)."""
    from fmus.common.atmosphere import density
    from fmus.controller.detection import desired_moment
    from fmus.controller.flight_controller import CONTROL_DERIVATIVES

    p = controller.p
    a = controller.update(0.0, replace(FLIGHT, ground_force=800.0)).reel_speed_ref
    assert a == pytest.approx(p.k_winch * 100.0, rel=1e-12)
    r_ref = controller.guidance.r_ref
    for dr in (-10.0, 10.0):
        out = controller.update(0.01, replace(FLIGHT, rates=(0.0, 0.0, r_ref + dr)))
        assert abs(out.rudder) == pytest.approx(p.rudder_limit, rel=1e-12)
    out = controller.update(0.02, replace(FLIGHT, rates=(0.0, 0.0, r_ref + 0.01)))
    assert out.rudder == pytest.approx(p.k_r * -0.01, rel=1e-9)
    d = {k: controller.aero.derivative(k, FLIGHT.alpha) for k in CONTROL_DERIVATIVES}
    qbar = 0.5 * density(-FLIGHT.position[2]) * FLIGHT.airspeed**2
    assert out.desired_moment == pytest.approx(desired_moment(
        qbar, p.S, p.b, p.c, d, 0.0, 0.0, out.rudder), rel=1e-12)


def test_the_plants_rotors_deliver_the_yaw_moment_the_controller_allocates(controller):
    """After detection, the commanded speeds fed to the aircraft's rotor model (eqs (1)-(5),
    (7), (10) at the measured state) give the yaw moment the controller reports, within the
    error of its Omega^2 model b_i, c_i = T_i,max, Q_i,max / Omega_max^2 of section 3.3 (13 %
    here; the windmilling torque of a slow rotor is not c_i Omega^2)."""
    from fmus.common.atmosphere import density
    from fmus.common.rotor import RotorSet

    p = controller.p
    controller.update(0.0, FLIGHT)
    r_ref = controller.guidance.r_ref
    h = -FLIGHT.position[2]
    for dr in (-0.05, 0.05, 0.2):
        m = replace(FLIGHT, rates=(0.0, 0.0, r_ref + dr))
        out = _recovering(FlightController(p, controller.aero, controller.tables), m)
        v_rel = velocity_from_air_data(m.airspeed, m.alpha, m.beta)
        _, _, moment, _ = RotorSet(controller.tables, p.layout).forces(
            v_rel, m.rates, out.rotors, h, density(h))
        assert moment[2] == pytest.approx(out.rotor_moment[2], rel=0.2), dr
