"""Traction frame of eq (11) and the orbit guidance of eq (12), section 3.1.

Expected values come from the printed formulas evaluated by hand, from rotation matrices built
independently with numpy, and from the geometry of the vector-field law.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.common import quaternion as quat
from fmus.controller.traction import TractionFrame, orbit_guidance, wrap_angle

TH = math.radians(30.0)


def rot_x(a: float) -> np.ndarray:
    """Right-hand rotation matrix about X (active: maps body components to A components)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Right-hand rotation matrix about Y."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hand_axes(theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """L, M, N of the consistent rotation in frame A, written out by hand."""
    s, c = math.sin(theta), math.cos(theta)
    return np.array([-s, 0.0, -c]), np.array([0.0, -1.0, 0.0]), np.array([-c, 0.0, s])


def frame_axes(frame: TractionFrame) -> np.ndarray:
    """Columns L, M, N of frame B expressed in A, from the frame's quaternion."""
    q = frame.rotation
    return np.array([quat.rotate(q, e) for e in np.eye(3)]).T


# --------------------------------------------------------------------------- origin, eq (11)

@pytest.mark.parametrize(
    ("l_min", "h_min", "radius", "theta", "expected"),
    [
        # h_c = 30 + 20 cos 60 = 40, sqrt(30^2 + 40^2) = 50
        (30.0, 30.0, 20.0, math.radians(60.0), (50.0, 0.0, -40.0)),
        # h_c = 12 + 7 cos 90 = 12, sqrt(5^2 + 12^2) = 13
        (5.0, 12.0, 7.0, 0.5 * math.pi, (13.0, 0.0, -12.0)),
        # h_c = 10 + 15 cos 0 = 25, sqrt(60^2 + 25^2) = 65
        (60.0, 10.0, 15.0, 0.0, (65.0, 0.0, -25.0)),
    ],
)
def test_origin_eq11(l_min, h_min, radius, theta, expected):
    """O_B = (sqrt(l_min^2 + h_c^2), 0, -h_c) with h_c = h_min + R_t cos(theta_h), eq (11)."""
    frame = TractionFrame(l_min=l_min, h_min=h_min, radius=radius, elevation=theta)
    assert frame.origin == pytest.approx(expected, abs=1e-12)


# --------------------------------------------------------------------------- rotation

@pytest.mark.parametrize("theta", [TH, math.radians(10.0), math.radians(55.0)])
def test_consistent_rotation_axes(theta):
    """Default q_Y(theta_h + pi/2) q_X(pi): L = (-sin, 0, -cos), M = -Y, N = (-cos, 0, sin)."""
    axes = frame_axes(TractionFrame(elevation=theta))
    for k, axis in enumerate(hand_axes(theta)):
        assert axes[:, k] == pytest.approx(axis, abs=1e-12)
    # the same matrix built independently: rotate by theta + pi/2 about Y after pi about X
    assert axes == pytest.approx(rot_y(theta + 0.5 * math.pi) @ rot_x(math.pi), abs=1e-12)


def test_consistent_rotation_is_right_handed():
    """L x M = N and the axes are orthonormal (det +1)."""
    axes = frame_axes(TractionFrame())
    assert axes.T @ axes == pytest.approx(np.eye(3), abs=1e-12)
    assert np.cross(axes[:, 0], axes[:, 1]) == pytest.approx(axes[:, 2], abs=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0, abs=1e-12)


def test_consistent_frame_geometry():
    """L points up (negative Z) and upwind; N points down towards the ground along the axis."""
    L, _, N = frame_axes(TractionFrame()).T
    assert L[2] < 0.0 and L[0] < 0.0
    assert N[2] > 0.0 and N[0] < 0.0
    # -N rises at the helix elevation theta_h above the ground plane
    assert math.atan2(N[2], -N[0]) == pytest.approx(TH, abs=1e-12)


@pytest.mark.parametrize("s", [-25.0, 0.0, 10.0, 120.0])
def test_axis_points_map_to_circle_centre(s):
    """Points O_B + s (cos th, 0, -sin th) on the helix axis map to (L, M, N) = (0, 0, -s)."""
    frame = TractionFrame()
    o = np.array(frame.origin)
    point = o + s * np.array([math.cos(TH), 0.0, -math.sin(TH)])
    assert frame.to_frame(tuple(point)) == pytest.approx((0.0, 0.0, -s), abs=1e-9)
    assert frame.axis_point(s) == pytest.approx(tuple(point), abs=1e-9)


def test_literal_rotation_puts_L_along_axis():
    """Printed theta_h + pi: L = (-cos, 0, sin) along the helix axis, N = (sin, 0, cos) across."""
    axes = frame_axes(TractionFrame(literal_rotation=True))
    s, c = math.sin(TH), math.cos(TH)
    assert axes == pytest.approx(rot_y(TH + math.pi) @ rot_x(math.pi), abs=1e-12)
    assert axes[:, 0] == pytest.approx([-c, 0.0, s], abs=1e-12)
    assert axes[:, 1] == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)
    assert axes[:, 2] == pytest.approx([s, 0.0, c], abs=1e-12)
    helix_axis = np.array([math.cos(TH), 0.0, -math.sin(TH)])
    assert abs(axes[:, 0] @ helix_axis) == pytest.approx(1.0, abs=1e-12)
    assert axes[:, 2] @ helix_axis == pytest.approx(0.0, abs=1e-12)
    # a point on the helix axis now has L = -s and N = 0: it is not the circle's centre
    frame = TractionFrame(literal_rotation=True)
    p = np.array(frame.origin) + 30.0 * helix_axis
    assert frame.to_frame(tuple(p)) == pytest.approx((-30.0, 0.0, 0.0), abs=1e-9)


# --------------------------------------------------------------------------- to_frame

def test_to_frame_components_along_axes():
    """to_frame(O_B + a L + b M + c N) = (a, b, c) with the hand-computed axes."""
    frame = TractionFrame()
    L, M, N = hand_axes(TH)
    coeffs = (12.5, -7.0, 3.25)
    p = np.array(frame.origin) + coeffs[0] * L + coeffs[1] * M + coeffs[2] * N
    assert frame.to_frame(tuple(p)) == pytest.approx(coeffs, abs=1e-9)
    v = 40.0 * M - 2.0 * N
    assert frame.velocity_to_frame(tuple(v)) == pytest.approx((0.0, 40.0, -2.0), abs=1e-9)


@pytest.mark.parametrize("literal", [False, True])
def test_to_frame_round_trip(literal):
    """rotate(q_B/A, to_frame(p)) + O_B = p and rotate(q_B/A, velocity_to_frame(v)) = v."""
    frame = TractionFrame(literal_rotation=literal)
    rng = np.random.default_rng(11)
    o = np.array(frame.origin)
    for p, v in zip(rng.normal(0.0, 100.0, (5, 3)), rng.normal(0.0, 30.0, (5, 3)), strict=True):
        back = np.array(quat.rotate(frame.rotation, frame.to_frame(tuple(p)))) + o
        assert back == pytest.approx(p, abs=1e-9)
        v_back = quat.rotate(frame.rotation, frame.velocity_to_frame(tuple(v)))
        assert v_back == pytest.approx(tuple(v), abs=1e-9)
        # a velocity is not translated: it transforms like a position relative to O_B
        assert frame.velocity_to_frame(tuple(v)) == pytest.approx(
            frame.to_frame(tuple(o + v)), abs=1e-9)


# --------------------------------------------------------------------------- guidance, eq (12)

R_T = 40.0
K_C = 0.6
K_V = 1.5


def circle_state(phi: float, d: float, speed: float = 35.0, turn: float = 0.0):
    """Position at angle phi, distance d; velocity anticlockwise-tangential rotated by turn."""
    pos = (d * math.cos(phi), d * math.sin(phi), -5.0)
    course = phi + 0.5 * math.pi + turn
    vel = (speed * math.cos(course), speed * math.sin(course), -3.0)
    return pos, vel


CUT_ANGLES = [0.0, 0.3, 0.5 * math.pi - 1e-9, 0.5 * math.pi + 1e-9, 2.0, math.pi - 1e-9,
              math.pi, -math.pi + 1e-9, -2.5, -0.5 * math.pi]


@pytest.mark.parametrize("phi", CUT_ANGLES)
def test_on_circle_tangential_gives_zero_rate(phi):
    """d = R_t, anticlockwise tangential flight: r_ref = 0, also near the +/-pi cuts of atan2."""
    pos, vel = circle_state(phi, R_T)
    g = orbit_guidance(pos, vel, R_T, K_C, K_V)
    assert g.d == pytest.approx(R_T, rel=1e-12)
    assert g.r_ref == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize("phi", CUT_ANGLES)
def test_outside_circle_turns_inward(phi):
    """d = 2 R_t, K_c = 1: r_ref = K_v atan(1) > 0 and the commanded course points inward."""
    pos, vel = circle_state(phi, 2.0 * R_T)
    g = orbit_guidance(pos, vel, R_T, 1.0, K_V)
    assert g.r_ref == pytest.approx(K_V * 0.25 * math.pi, abs=1e-7)
    radial = np.array([math.cos(phi), math.sin(phi)])
    tangent = np.array([-math.sin(phi), math.cos(phi)])
    course = np.array([math.cos(g.chi_c), math.sin(g.chi_c)])
    # pi/2 + pi/4 from the outward radial: inward and still anticlockwise
    assert course @ radial == pytest.approx(-math.sqrt(0.5), abs=1e-9)
    assert course @ tangent == pytest.approx(math.sqrt(0.5), abs=1e-9)


@pytest.mark.parametrize("phi", CUT_ANGLES)
def test_inside_circle_turns_outward(phi):
    """d = R_t / 2: r_ref = K_v atan(-K_c / 2) < 0 and the commanded course points outward."""
    pos, vel = circle_state(phi, 0.5 * R_T)
    g = orbit_guidance(pos, vel, R_T, K_C, K_V)
    assert g.r_ref < 0.0
    assert g.r_ref == pytest.approx(K_V * math.atan(-0.5 * K_C), abs=1e-7)
    radial = np.array([math.cos(phi), math.sin(phi)])
    tangent = np.array([-math.sin(phi), math.cos(phi)])
    course = np.array([math.cos(g.chi_c), math.sin(g.chi_c)])
    assert course @ radial > 0.0
    assert course @ tangent > 0.0


@pytest.mark.parametrize("phi", [math.pi - 0.01, -math.pi + 0.01, 0.5 * math.pi - 0.01])
@pytest.mark.parametrize("turn", [0.05, -0.05])
def test_course_error_wrapped_across_cut(phi, turn):
    """Velocity rotated by turn from the on-circle course gives r_ref = -K_v turn, not ~2 pi K_v."""
    pos, vel = circle_state(phi, R_T, turn=turn)
    g = orbit_guidance(pos, vel, R_T, K_C, K_V)
    assert g.r_ref == pytest.approx(-K_V * turn, abs=1e-9)


def test_guidance_through_frame_on_circle():
    """A point on the circle built in A from the frame axes, flying anticlockwise: r_ref = 0."""
    frame = TractionFrame()
    L, M, N = hand_axes(TH)
    for phi in np.linspace(-math.pi, math.pi, 9):
        p = np.array(frame.origin) + R_T * (math.cos(phi) * L + math.sin(phi) * M) - 20.0 * N
        v = 35.0 * (-math.sin(phi) * L + math.cos(phi) * M) - 2.0 * N
        g = orbit_guidance(frame.to_frame(tuple(p)), frame.velocity_to_frame(tuple(v)), R_T,
                           K_C, K_V)
        assert g.d == pytest.approx(R_T, rel=1e-9)
        assert g.N == pytest.approx(-20.0, abs=1e-9)
        assert g.r_ref == pytest.approx(0.0, abs=1e-7)


# --------------------------------------------------------------------------- wrap_angle

@pytest.mark.parametrize(
    ("a", "expected"),
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3.0 * math.pi, math.pi),
     (-3.0 * math.pi, math.pi), (2.0 * math.pi, 0.0), (2.0 * math.pi - 0.1, -0.1),
     (-2.0 * math.pi + 0.1, 0.1), (7.0, 7.0 - 2.0 * math.pi), (-4.0, 2.0 * math.pi - 4.0)],
)
def test_wrap_angle_values(a, expected):
    """wrap_angle returns the representative in (-pi, pi] (pi itself for odd multiples of pi)."""
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_range_and_congruence():
    """For many angles the result lies in (-pi, pi] and differs from the input by k 2 pi."""
    for a in np.random.default_rng(3).uniform(-50.0, 50.0, 500):
        w = wrap_angle(float(a))
        assert -math.pi < w <= math.pi
        k = (a - w) / (2.0 * math.pi)
        assert k == pytest.approx(round(k), abs=1e-9)
