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
