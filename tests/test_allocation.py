"""Quad-rotor allocation and saturation management, section 3.3, eqs (14)-(16) and Fig. 7.

Equal rotors make the consistent effectiveness matrix a scaled Hadamard matrix: with
W_i = Omega_i^2,
    W = F/(4b) (1,1,1,1) + M_x/(4 b y_p) (-1,1,1,-1) + M_y/(4 b x_p) (1,-1,1,-1)
        + M_z/(4c) (1,1,-1,-1)
(columns orthogonal; the yaw signs are -spin = (1, 1, -1, -1)). The expected saturated speeds and
delivered moments below are worked out by hand from this closed form, in units of W_max.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.common.rotor import RPM, RotorLayout
from fmus.controller import allocation as al

LAYOUT = RotorLayout()
XP, YP = LAYOUT.x_p, LAYOUT.y_p
W_MAX = (5000.0 * RPM) ** 2
W_MIN = (1000.0 * RPM) ** 2  # = W_MAX / 25
T_MAX, Q_MAX = 300.0, 6.0  # N, N m per rotor at Omega_max
B_EQ = T_MAX / W_MAX
C_EQ = Q_MAX / W_MAX
# per unit of W_MAX: 4 b = 1200 N, 4 b y_p = 840 N m, 4 b x_p = 660 N m, 4 c = 24 N m


def equal_rotors(literal: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(E, B) for four identical rotors."""
    E = al.effectiveness_matrix(np.full(4, B_EQ), np.full(4, C_EQ), XP, YP, LAYOUT.spins,
                                literal)
    return E, al.allocation_matrix(E, literal)


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    """Cosine of the angle between two vectors."""
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def hadamard_w(F: float, M: tuple[float, float, float]) -> np.ndarray:
    """Unsaturated W from the closed form in the module docstring (independent of the code)."""
    mx, my, mz = M
    return (F / (4 * B_EQ) * np.ones(4)
            + mx / (4 * B_EQ * YP) * np.array([-1.0, 1.0, 1.0, -1.0])
            + my / (4 * B_EQ * XP) * np.array([1.0, -1.0, 1.0, -1.0])
            + mz / (4 * C_EQ) * np.array([1.0, 1.0, -1.0, -1.0]))


# --------------------------------------------------------------------------- eq (15)

@pytest.mark.parametrize("equal", [True, False])
def test_columns_from_first_principles(equal):
    """Column i = (T, (r_i x F_i)_x, (r_i x F_i)_y, -spin_i Q) of rotor i with F_i = (0, 0, -T)."""
    rng = np.random.default_rng(2)
    b = np.full(4, B_EQ) if equal else B_EQ * rng.uniform(0.6, 1.4, 4)
    c = np.full(4, C_EQ) if equal else C_EQ * rng.uniform(0.6, 1.4, 4)
    E = al.effectiveness_matrix(b, c, XP, YP, LAYOUT.spins)
    positions = [(XP, YP, 0.0), (-XP, -YP, 0.0), (XP, -YP, 0.0), (-XP, YP, 0.0)]  # 1 FR .. 4 RR
    spins = (-1.0, -1.0, 1.0, 1.0)  # 1, 2 counter-clockwise from above, 3, 4 clockwise
    assert tuple(LAYOUT.positions()) == tuple(positions)
    assert tuple(LAYOUT.spins) == spins
    for i in range(4):
        thrust, torque = b[i], c[i]  # at W_i = 1
        moment = np.cross(positions[i], [0.0, 0.0, -thrust])
        expected = [thrust, moment[0], moment[1], -spins[i] * torque]
        assert E[:, i] == pytest.approx(expected, rel=1e-12, abs=1e-18)
        assert moment[2] == 0.0
    # roll arm y_p, pitch arm x_p: front-right rotor 1 rolls left (-y_p T) and pitches up (+x_p T)
    assert E[1, 0] == pytest.approx(-YP * b[0], rel=1e-12)
    assert E[2, 0] == pytest.approx(XP * b[0], rel=1e-12)


def test_literal_matrix_printed_and_singular():
    """Printed eq (15) (x_p in roll, y_p in pitch, unsigned c_i) has rank 3, the consistent 4."""
    E_lit, B_lit = equal_rotors(literal=True)
    b, c = B_EQ, C_EQ
    printed = np.array([[b, b, b, b],
                        [-b * XP, b * XP, b * XP, -b * XP],
                        [b * YP, -b * YP, b * YP, -b * YP],
                        [c, c, c, c]])
    assert E_lit == pytest.approx(printed, rel=1e-12)
    assert np.linalg.matrix_rank(E_lit) == 3
    E, B = equal_rotors()
    assert np.linalg.matrix_rank(E) == 4
    assert B @ E == pytest.approx(np.eye(4), abs=1e-9)
    # with the literal matrix the yaw moment is tied to the thrust: M_z = (c / b) F_Tz always
    out = E_lit @ (B_lit @ np.array([500.0, 10.0, -5.0, 3.0]))
    assert out[3] == pytest.approx(C_EQ / B_EQ * out[0], rel=1e-9)


def test_zero_thrust_allocation_sums_to_zero():
    """F_Tz,d = 0: sum b_i W_i = 0 for any M_d, so some W_i are negative (unequal rotors too)."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        b = B_EQ * rng.uniform(0.6, 1.4, 4)
        c = C_EQ * rng.uniform(0.6, 1.4, 4)
        B = al.allocation_matrix(al.effectiveness_matrix(b, c, XP, YP, LAYOUT.spins))
        M = rng.uniform(-20.0, 20.0, 3)
        w = B @ np.concatenate([[0.0], M])
        assert b @ w == pytest.approx(0.0, abs=1e-9 * np.abs(b * w).sum())
        assert w.min() < 0.0 < w.max()


# --------------------------------------------------------------------------- eq (14), no limit

@pytest.mark.parametrize("mode", al.MODES)
def test_unsaturated_request_reproduced(mode):
    """F 1000 N, M (30, 20, 3) N m fits in [W_min, W_max]: case 0 and E W = request to 1e-9."""
    E, B = equal_rotors()
    request = np.array([1000.0, 30.0, 20.0, 3.0])
    w, case = al.saturate(B, request[0], request[1:], W_MIN, W_MAX, mode)
    assert case == 0
    # W/W_max = 0.8333 + 0.0357 (-1,1,1,-1) + 0.0303 (1,-1,1,-1) + 0.125 (1,1,-1,-1)
    assert w == pytest.approx(hadamard_w(1000.0, (30.0, 20.0, 3.0)), rel=1e-9)
    assert W_MIN < w.min() and w.max() < W_MAX
    assert al.delivered(E, w) == pytest.approx(request, rel=1e-9)


# --------------------------------------------------------------------------- Fig. 7, "scaled"

def test_case1_yaw_scaled_up():
    """Case 1, F = 0, M_z = 2: K_u = 12 drives pairs to +/-W_max; clipped, M_z = 2c(W_max - W_min).

    Unsaturated W = (1, 1, -1, -1) W_max/12 (none above W_max). K_u = W_max / (W_max/12) = 12
    gives (1, 1, -1, -1) W_max; the clip lifts 3 and 4 to W_min. Delivered: yaw-only (cosine 1),
    M_z = 2 c (W_max - W_min) = 11.52 N m, 5.76 times the request, thrust 2 b (W_max + W_min) =
    624 N instead of 0.
    """
    E, B = equal_rotors()
    M = np.array([0.0, 0.0, 2.0])
    assert hadamard_w(0.0, tuple(M)) == pytest.approx(W_MAX / 12 * np.array([1, 1, -1, -1]))
    w, case = al.saturate(B, 0.0, M, W_MIN, W_MAX, "scaled")
    assert case == 1
    assert np.all((w >= W_MIN) & (w <= W_MAX))
    assert w == pytest.approx([W_MAX, W_MAX, W_MIN, W_MIN], rel=1e-9)
    out = al.delivered(E, w)
    assert cosine(out[1:], M) == pytest.approx(1.0, abs=1e-12)
    assert out[3] / M[2] == pytest.approx(2 * C_EQ * (W_MAX - W_MIN) / 2.0, rel=1e-9)
    assert out[3] / M[2] == pytest.approx(5.76, rel=1e-9)
    assert out[0] == pytest.approx(624.0, rel=1e-9)


def test_case1_mixed_scaled_couples_axes():
    """Case 1, F = 0, M = (84, 0, 1.2): K_u = 20/3 and the clip give (263.2, -110, 4) N m.

    Unsaturated W = (-0.05, 0.15, 0.05, -0.15) W_max (roll 0.1, yaw 0.05 per W_max). K_u = 1/0.15
    puts rotor 2 at W_max: (-1/3, 1, 1/3, -1); the clip lifts 1 and 4 to W_min = 0.04. Delivered:
    F = 300 (1.41333) = 424 N, M_x = 210 (1.25333) = 263.2, M_y = 165 (-2/3) = -110, M_z =
    6 (2/3) = 4 N m. The moment grows (ratio 3.40) and turns away from the request: the clip adds a
    pitch moment that was never asked for (cosine 0.923).
    """
    E, B = equal_rotors()
    M = np.array([84.0, 0.0, 1.2])
    assert hadamard_w(0.0, tuple(M)) == pytest.approx(W_MAX * np.array([-0.05, 0.15, 0.05, -0.15]))
    w, case = al.saturate(B, 0.0, M, W_MIN, W_MAX, "scaled")
    assert case == 1
    assert np.all((w >= W_MIN) & (w <= W_MAX))
    assert w == pytest.approx(W_MAX * np.array([0.04, 1.0, 1.0 / 3.0, 0.04]), rel=1e-9)
    out = al.delivered(E, w)
    assert out == pytest.approx([424.0, 263.2, -110.0, 4.0], rel=1e-9)
    expected = np.array([263.2, -110.0, 4.0])
    assert cosine(out[1:], M) == pytest.approx(cosine(expected, M), rel=1e-9)
    assert 0.92 < cosine(out[1:], M) < 0.925
    assert np.linalg.norm(out[1:]) / np.linalg.norm(M) == pytest.approx(
        np.linalg.norm(expected) / np.linalg.norm(M), rel=1e-9)
    assert out[3] > M[2]


def test_case2_scaled_robust_facts():
    """Case 2, F 1100 N, M_z 4.8: case 2, W in range, rotors 1, 2 at W_max, yaw-only, same sign.

    Unsaturated W = 0.9167 + 0.2 (1, 1, -1, -1) in W_max: rotors 1, 2 above W_max, none below W_min.
    Whatever the K_d/K_u path, the over-speed pair ends at W_max and the pair symmetry keeps M_x =
    M_y = 0 (its size: see test_case2_scaled_printed_rule_exact).
    """
    E, B = equal_rotors()
    M = np.array([0.0, 0.0, 4.8])
    assert hadamard_w(1100.0, tuple(M)) == pytest.approx(
        W_MAX * (1100.0 / 1200.0 + 0.2 * np.array([1, 1, -1, -1])))
    w, case = al.saturate(B, 1100.0, M, W_MIN, W_MAX, "scaled")
    assert case == 2
    assert np.all((w >= W_MIN) & (w <= W_MAX))
    assert w[:2] == pytest.approx([W_MAX, W_MAX], rel=1e-9)
    out = al.delivered(E, w)
    assert out[1:3] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert out[3] > 0.0


def test_case2_scaled_printed_rule_exact():
    """Printed K_d puts the smallest W on W_min exactly, so K_u never follows; the clip then gives
    (W_max, W_max, W_min, W_min): M_z = 2c(W_max - W_min) = 11.52 N m, F = 624 N, for every input.

    Case 2 at F = 1010 N, M_z = 4.2 (W = 0.8417 + 0.175 (1,1,-1,-1) W_max): K_d = 0.8017/0.175 =
    4.58 (the printed "scale down" enlarges the moment), W = (1.643, 1.643, 0.04, 0.04) W_max; none
    is below W_min, so the final clip gives the pairs (W_max, W_min). Case 3 towards case 2 (F 720,
    M_z 14.4: W = 0.6 + 0.6 (1,1,-1,-1), above by 0.2 > below by 0.04) takes the same path.
    """
    E, B = equal_rotors()
    inputs = [(1010.0, 4.2), (1010.0 + 1e-9, 4.2), (1010.0 + 2e-9, 4.2), (1100.0, 4.8),
              (1100.0 + 1e-9, 4.8), (720.0, 14.4), (720.0 + 1e-9, 14.4)]
    for F, mz in inputs:
        w, case = al.saturate(B, F, np.array([0.0, 0.0, mz]), W_MIN, W_MAX, "scaled")
        assert case in (2, 3)
        out = al.delivered(E, w)
        assert out[3] == pytest.approx(2 * C_EQ * (W_MAX - W_MIN), rel=1e-9), f"F = {F!r}"
        assert out[0] == pytest.approx(624.0, rel=1e-9), f"F = {F!r}"


@pytest.mark.parametrize("F", [0.0, 30.0])
def test_a_k_d_that_would_reverse_the_moment_gives_way_to_k_u(F):
    """Case 3 towards case 2 at small thrust with roll and pitch together, M = (-504, 396,
    14.4) N m: W = (1.8, -0.6, -0.6, -0.6) W_max at F = 0 (hadamard_w), so the printed K_d =
    (W_min - B F)/(B M) of a rotor at -0.6 is negative and would deliver -M. K_u runs instead:
    the moment keeps its direction (cosine 1 before the clip lifts the low rotors to W_min,
    positive after it)."""
    E, B = equal_rotors()
    M = np.array([-504.0, 396.0, 14.4])
    w0 = hadamard_w(F, tuple(M))
    assert np.any(w0 > W_MAX) and np.any(w0 < W_MIN)
    assert (w0.max() - W_MAX) >= (W_MIN - w0.min())  # towards case 2: K_d first, as printed
    i = int(np.argmin(w0))
    assert (W_MIN - B[i, 0] * F) / (B[i, 1:] @ M) < 0.0  # the printed K_d
    w, case = al.saturate(B, F, M, W_MIN, W_MAX, "scaled")
    assert case == 3
    assert np.all((w >= W_MIN) & (w <= W_MAX))
    assert cosine(al.delivered(E, w)[1:], M) > 0.9
    assert w.max() == pytest.approx(W_MAX, rel=1e-9)  # K_u: the largest rotor at W_max


def test_case3_towards_case1_scaled():
    """Case 3, F 600 N, M_z 14.4: lower limit exceeded most, K_u = 5/6, M_z 11.52 (ratio 0.8).

    Unsaturated W = 0.5 + 0.6 (1, 1, -1, -1) W_max: above W_max by 0.1, below W_min by 0.14, so the
    case 1 rule runs: K_u = (1 - 0.5)/0.6 gives (1, 1, 0, 0); the clip lifts 3, 4 to W_min.
    Delivered yaw-only (cosine 1), M_z = 2c(W_max - W_min) = 11.52 N m = 0.8 x request, F = 624 N.
    """
    E, B = equal_rotors()
    M = np.array([0.0, 0.0, 14.4])
    w, case = al.saturate(B, 600.0, M, W_MIN, W_MAX, "scaled")
    assert case == 3
    assert np.all((w >= W_MIN) & (w <= W_MAX))
    assert w == pytest.approx([W_MAX, W_MAX, W_MIN, W_MIN], rel=1e-9)
    out = al.delivered(E, w)
    assert cosine(out[1:], M) == pytest.approx(1.0, abs=1e-12)
    assert out[3] / M[2] == pytest.approx(0.8, rel=1e-9)
    assert out[0] == pytest.approx(624.0, rel=1e-9)


# --------------------------------------------------------------------------- Fig. 7, "offset"

@pytest.mark.parametrize(
    ("M", "thrust"),
    [
        # W = (1, 1, -1, -1)/12: lift by W_min + 1/12 -> 4 b W_max (0.04 + 0.08333) = 148 N
        ((0.0, 0.0, 2.0), 148.0),
        # W = (-0.05, 0.15, 0.05, -0.15): lift by 0.04 + 0.15 -> 1200 (0.19) = 228 N
        ((84.0, 0.0, 1.2), 228.0),
    ],
)
def test_offset_preserves_moment_when_it_fits(M, thrust):
    """Case 1, F = 0, "offset": collective lifted until min W = W_min; moment delivered exactly."""
    E, B = equal_rotors()
    M = np.array(M)
    w, case = al.saturate(B, 0.0, M, W_MIN, W_MAX, "offset")
    assert case == 1
    assert np.all((w >= W_MIN * (1 - 1e-12)) & (w <= W_MAX))
    assert w.min() == pytest.approx(W_MIN, rel=1e-9)
    out = al.delivered(E, w)
    assert out[1:] == pytest.approx(M, rel=1e-9, abs=1e-9)
    assert out[0] == pytest.approx(thrust, rel=1e-9)


@pytest.mark.parametrize(
    ("F", "M", "scale", "thrust", "case"),
    [
        # case 3: W = 0.5 + 0.6 h_z; the spread 2 s 0.6 must fit in 0.96 -> s = 0.8, lift to 0.52
        (600.0, (0.0, 0.0, 14.4), 0.8, 624.0, 3),
        # case 2: W = 0.9167 + 0.2 h_z, F kept: 0.9167 + 0.2 s = 1 -> s = 5/12
        (1100.0, (0.0, 0.0, 4.8), 5.0 / 12.0, 1100.0, 2),
        # case 3: W = (-0.5, 1.5, 0.5, -1.5); spread 3 s = 0.96 -> s = 0.32, lift 0.04 + 0.48
        (0.0, (840.0, 0.0, 12.0), 0.32, 624.0, 3),
    ],
)
def test_offset_shrinks_moment_when_it_does_not_fit(F, M, scale, thrust, case):
    """"offset" when the request does not fit: delivered moment parallel (cos 1), s < 1 times it."""
    E, B = equal_rotors()
    M = np.array(M)
    w, got_case = al.saturate(B, F, M, W_MIN, W_MAX, "offset")
    assert got_case == case
    assert np.all((w >= W_MIN * (1 - 1e-12)) & (w <= W_MAX))
    assert w.max() == pytest.approx(W_MAX, rel=1e-9)
    out = al.delivered(E, w)
    assert cosine(out[1:], M) == pytest.approx(1.0, abs=1e-12)
    ratio = np.linalg.norm(out[1:]) / np.linalg.norm(M)
    assert ratio < 1.0
    assert ratio == pytest.approx(scale, rel=1e-9)
    assert out[0] == pytest.approx(thrust, rel=1e-9)


def test_unknown_mode_rejected():
    """An unknown saturation mode raises ValueError when saturation is needed."""
    _, B = equal_rotors()
    with pytest.raises(ValueError, match="unknown saturation mode"):
        al.saturate(B, 0.0, np.array([0.0, 0.0, 2.0]), W_MIN, W_MAX, "bogus")


def test_speed_limits_are_squared_rpm():
    """1000 and 5000 rpm are 104.72 and 523.60 rad/s; W_min = W_max / 25."""
    assert math.sqrt(W_MIN) == pytest.approx(104.7197551, rel=1e-9)
    assert math.sqrt(W_MAX) == pytest.approx(523.5987756, rel=1e-9)
    assert W_MIN == pytest.approx(W_MAX / 25.0, rel=1e-12)


def test_case1_k_u_with_collective_thrust_puts_the_largest_rotor_at_w_max():
    """Eq (16) with F_Tz,d = 120 N, M = (84, 0, 1.2): W = 0.1 + (-0.05, 0.15, 0.05, -0.15) W_max
    (hadamard_w), rotor 4 below W_min, none above. K_u = (1 - 0.1) / 0.15 = 6 puts rotor 2 on
    W_max: W = 0.1 + 6 (-0.05, 0.15, 0.05, -0.15) = (-0.2, 1, 0.4, -0.8) W_max, clipped to
    (W_min, W_max, 0.4 W_max, W_min)."""
    _, B = equal_rotors()
    M = np.array([84.0, 0.0, 1.2])
    assert hadamard_w(120.0, tuple(M)) == pytest.approx(
        W_MAX * np.array([0.05, 0.25, 0.15, -0.05]))
    w, case = al.saturate(B, 120.0, M, W_MIN, W_MAX, "scaled")
    assert case == 1
    assert w == pytest.approx([W_MIN, W_MAX, 0.4 * W_MAX, W_MIN], rel=1e-9)
