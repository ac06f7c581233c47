"""Aircraft physics of sections 2.2-2.3: rigid body, aerodynamics, rotors, actuators."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from fmus.aircraft.model import (
    AircraftModel,
    AircraftParams,
    Inputs,
    air_data,
    initial_state,
    wind_to_body,
)
from fmus.common import quaternion as quat
from fmus.common.aero import DATA_DIR, AeroData, AeroDataError
from fmus.common.aero_derivation import derive, moments_to_body, rates_to_body
from fmus.common.atmosphere import density
from fmus.common.rigid_body import angular_acceleration, gravity_body, inertia_constants
from fmus.common.rotor import (
    RPM,
    RotorLayout,
    RotorParams,
    RotorSet,
    gyroscopic_moment,
    rotor_torque,
    solve_rotor,
)

G = 9.80665
J = np.array([[1.74, 0.0, 0.02], [0.0, 0.28, 0.0], [0.02, 0.0, 1.83]])  # J_xz = -0.02 (Table 1)


def rodrigues(axis, angle) -> np.ndarray:
    """Rotation matrix of a right-hand rotation (independent of the quaternion code)."""
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def quat_of(axis, angle):
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    return (math.cos(angle / 2), *(n * math.sin(angle / 2)))


@pytest.fixture(scope="module")
def aero() -> AeroData:
    return AeroData.load()


def model(aero, rotor_tables=None, **kw) -> AircraftModel:
    rotors = RotorSet(rotor_tables, RotorLayout()) if rotor_tables is not None else None
    return AircraftModel(AircraftParams(**kw), aero, rotors)


# ------------------------------------------------------------------ rigid body

def test_rotational_equations_match_euler_equations():
    """c1..c9 with r_dot = (c8 p - c2 r) q + ... equal J^-1 (M - w x J w) (erratum 3)."""
    c = inertia_constants(1.74, 0.28, 1.83, -0.02)
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = rng.normal(size=3) * 2.0
        m = rng.normal(size=3) * 20.0
        expected = np.linalg.solve(J, m - np.cross(w, J @ w))
        assert np.allclose(angular_acceleration(c, *w, *m), expected, rtol=1e-12, atol=1e-12)
    w, m = np.array([0.3, 0.5, 0.9]), np.zeros(3)
    literal = angular_acceleration(c, *w, *m, literal_yaw=True)
    assert not np.isclose(literal[2], np.linalg.solve(J, -np.cross(w, J @ w))[2], rtol=1e-6)


@pytest.mark.parametrize("jxz", [1.79, -1.79, 2.0])
def test_an_inertia_that_is_not_positive_definite_is_refused(jxz):
    """Jxx Jzz > Jxz^2 is the symmetric J's positive definiteness (with Jyy > 0); at and past
    that bound J has a zero or negative eigenvalue and the constants are refused."""
    assert np.linalg.eigvalsh([[1.74, 0, -jxz], [0, 0.28, 0], [-jxz, 0, 1.83]]).min() <= 0
    with pytest.raises(ValueError, match="not positive definite"):
        inertia_constants(1.74, 0.28, 1.83, jxz)


def test_gravity_and_rotation_match_an_independent_rotation_matrix():
    """g_body = R^T (0, 0, g) with g_y = 2g(q2 q3 + q0 q1) (erratum 2); rotate() is R v."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        axis, angle = rng.normal(size=3), rng.uniform(-math.pi, math.pi)
        R, q = rodrigues(axis, angle), quat_of(axis, angle)
        assert np.allclose(gravity_body(q, G), R.T @ [0, 0, G], atol=1e-12)
        v = rng.normal(size=3)
        assert np.allclose(quat.rotate(q, tuple(v)), R @ v, atol=1e-12)
        assert np.allclose(quat.rotate_inverse(q, tuple(v)), R.T @ v, atol=1e-12)


def test_free_fall_at_g_with_aerodynamics_and_rotors_off(aero):
    """No aerodynamics, rotors or tether: the CG falls at g whatever the attitude and spin."""
    ac = model(aero, aero_enabled=False, rotors_enabled=False)
    q0 = quat_of((1.0, 2.0, 0.5), 0.7)
    x = initial_state((0.0, 0.0, -500.0), (0.0, 0.0, 0.0), q0, rates=(0.4, -0.3, 0.8))
    u = Inputs()
    t, h = 0.0, 0.01
    for _ in range(300):
        x = ac.step(x, u, h)
        t += h
    # integrated in rotating body axes, so RK4's error (about (w h)^5 per step) remains
    v_a = quat.rotate(tuple(x[6:10]), tuple(x[3:6]))
    assert np.allclose(v_a, (0.0, 0.0, G * t), rtol=1e-6, atol=1e-6)
    assert np.allclose(x[0:3], (0.0, 0.0, -500.0 + 0.5 * G * t * t), rtol=1e-7, atol=1e-6)


def test_quaternion_stays_unit_and_angular_momentum_is_conserved(aero):
    """Torque-free tumbling for 600 s: |q| stays 1 without renormalisation, and the inertial
    angular momentum R J w and the rotational energy stay constant."""
    ac = model(aero, aero_enabled=False, rotors_enabled=False)
    x = initial_state((0.0, 0.0, -2000.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                      rates=(1.0, 2.0, 0.5))
    norm_err, h_err, e_err = 0.0, 0.0, 0.0
    w0 = np.array(x[10:13])
    h0 = J @ w0
    e0 = 0.5 * w0 @ J @ w0
    for _ in range(60000):
        x = ac.step(x, Inputs(), 0.01)
        q = tuple(x[6:10])
        w = np.array(x[10:13])
        norm_err = max(norm_err, abs(math.sqrt(sum(v * v for v in q)) - 1.0))
        h_err = max(h_err, np.linalg.norm(np.array(quat.rotate(q, tuple(J @ w))) - h0))
        e_err = max(e_err, abs(0.5 * w @ J @ w - e0))
    assert norm_err < 1e-8
    assert h_err / np.linalg.norm(h0) < 1e-6 and e_err / e0 < 1e-6


def test_constant_body_rate_gives_the_analytic_attitude(aero):
    """A constant pitch rate about the principal y axis turns the attitude by q t about y."""
    ac = model(aero, aero_enabled=False, rotors_enabled=False)
    q_init = quat_of((0.3, -0.2, 1.0), 1.1)
    rate = 0.8
    x = initial_state((0.0, 0.0, -2000.0), (0.0, 0.0, 0.0), q_init, rates=(0.0, rate, 0.0))
    T = 20.0
    for _ in range(2000):
        x = ac.step(x, Inputs(), 0.01)
    expected = quat.multiply(q_init, (math.cos(rate * T / 2), 0.0, math.sin(rate * T / 2), 0.0))
    assert np.allclose(x[6:10], expected, atol=1e-9)
    assert np.allclose(x[10:13], (0.0, rate, 0.0), atol=1e-12)


# ------------------------------------------------------------------ aerodynamics

def test_air_data_and_wind_axes_conventions():
    """alpha = atan2(w, u), beta = asin(v / V) of the velocity relative to the air; drag opposes
    it and lift is normal to it, upwards for positive alpha."""
    va, alpha, beta = air_data((30.0, 2.0, 3.0))
    assert va == pytest.approx(math.sqrt(913.0))
    assert alpha == pytest.approx(math.atan2(3.0, 30.0))
    assert beta == pytest.approx(math.asin(2.0 / va))
    v_rel = np.array([30.0, 2.0, 3.0]) / va
    drag = np.array(wind_to_body(alpha, beta, 10.0, 0.0, 0.0))
    lift = np.array(wind_to_body(alpha, beta, 0.0, 0.0, 10.0))
    assert np.allclose(drag, -10.0 * v_rel, atol=1e-12)
    assert abs(lift @ v_rel) < 1e-12 and lift[2] < 0.0


def test_aircraft_sees_the_wind_as_relative_airflow(aero):
    """At rest in a 15 m/s head wind the aircraft has 15 m/s airspeed, zero alpha, and drag
    pushes it downwind."""
    ac = model(aero, rotors_enabled=False)
    x = initial_state((0.0, 0.0, -100.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    _, det = ac.evaluate(x, Inputs(wind=(-15.0, 0.0, 0.0)), detail=True)
    assert det.airspeed == pytest.approx(15.0)
    assert det.alpha == pytest.approx(0.0) and det.beta == pytest.approx(0.0)
    assert det.aero_force[0] < 0.0


def _trim_glide(aero, alpha):
    """Steady wings-level glide at angle of attack alpha: (V, gamma, elevator)."""
    cm0 = aero.coefficients(alpha, 0, 0, 0, 0, 0, 0, 0)[4]
    de = -cm0 / aero.derivative("Cm_de", alpha)
    cd, _, cl, *_ = aero.coefficients(alpha, 0, 0, 0, 0, 0, de, 0)
    gamma = -math.atan2(cd, cl)
    rho = density(100.0)
    v = math.sqrt(AircraftParams().mass * G * math.cos(gamma) / (0.5 * rho * 0.76 * cl))
    return v, gamma, de


def test_steady_glide_at_trim_balances_forces_and_moments(aero):
    """At a trimmed glide the accelerations vanish and 20 s later the glide is unchanged."""
    alpha = math.radians(5.0)
    v, gamma, de = _trim_glide(aero, alpha)
    ac = model(aero, rotors_enabled=False)
    q = quat.from_euler(0.0, alpha + gamma, 0.0)
    x = initial_state((0.0, 0.0, -100.0), (v * math.cos(alpha), 0.0, v * math.sin(alpha)), q,
                      deflections=(0.0, de, 0.0))
    u = Inputs(elevator_cmd=de)
    dx, _ = ac.evaluate(x, u)
    accel = np.array(dx[3:6])
    assert np.abs(accel).max() < 1e-9 * G
    assert np.abs(dx[10:13]).max() < 1e-9
    for _ in range(2000):
        x = ac.step(x, u, 0.01)
    va, a, b = air_data(quat.rotate_inverse(tuple(x[6:10]), quat.rotate(tuple(x[6:10]),
                                                                      tuple(x[3:6]))))
    # density rises slightly on the way down (about 60 m in 20 s), so allow a small drift
    assert va == pytest.approx(v, rel=5e-3)
    assert a == pytest.approx(alpha, abs=1e-3)
    assert abs(b) < 1e-9
    climb = -quat.rotate(tuple(x[6:10]), tuple(x[3:6]))[2] / va
    assert climb == pytest.approx(math.sin(gamma), abs=1e-3)


@pytest.mark.parametrize("name, body_axes", [("aero_default.json", False),
                                             ("aero_body_axes.json", True)])
def test_data_file_is_what_the_documented_derivation_gives(name, body_axes):
    """fmus/common/data/aero_default.json and aero_body_axes.json equal
    aero_derivation.derive() without and with the turn into body axes (provenance)."""
    committed = json.loads((DATA_DIR / name).read_text())
    assert committed == json.loads(json.dumps(derive(body_axes=body_axes)))


def test_the_body_axis_set_differs_where_the_wing_terms_are_turned():
    """At trim (7.5 deg) the body-axis set has C_lr about 0.16 and C_np about -0.22 where the
    default has the stability-axis 0.26 and -0.12 (aero_default.md); the fin-only and
    longitudinal derivatives are the same in both."""
    default, body = derive(), derive(body_axes=True)
    i = default["alpha_deg"].index(7.5)
    assert default["derivatives"]["Cl_r"][i] == pytest.approx(0.262, abs=2e-3)
    assert body["derivatives"]["Cl_r"][i] == pytest.approx(0.163, abs=2e-3)
    assert default["derivatives"]["Cn_p"][i] == pytest.approx(-0.123, abs=2e-3)
    assert body["derivatives"]["Cn_p"][i] == pytest.approx(-0.223, abs=2e-3)
    for k in ("CL_de", "Cm_q", "CY_beta", "CY_dr", "Cl_dr", "Cn_dr"):
        assert body["derivatives"][k] == default["derivatives"][k]
    assert body["static"] == default["static"]


def test_stability_axis_derivatives_are_turned_into_body_axes():
    """The wing's lateral derivatives are stability-axis forms; eq (9) needs body axes. At
    alpha, body rates (p, r) are stability rates (p cos a + r sin a, -p sin a + r cos a), and
    stability moments (L, N) are body ones (L cos a - N sin a, L sin a + N cos a): a pure body
    yaw rate rolls the stability axes by r sin a, so C_lr in body axes is C_lr,s cos^2 a +
    C_lp,s sin a cos a + ... (E&R 4.9). The turn keeps the trace and the determinant (a
    similarity) and is nothing at alpha 0."""
    lp, lr, np_, nr = -0.78, 0.26, -0.13, -0.05
    for a in (0.0, math.radians(7.5), math.radians(-20.0)):
        c, s = math.cos(a), math.sin(a)
        for p, r in ((1.0, 0.0), (0.0, 1.0), (0.3, -0.7)):
            ps, rs = c * p + s * r, -s * p + c * r
            ls, ns = lp * ps + lr * rs, np_ * ps + nr * rs
            blp, blr, bnp, bnr = rates_to_body(a, lp, lr, np_, nr)
            assert blp * p + blr * r == pytest.approx(c * ls - s * ns, abs=1e-12)
            assert bnp * p + bnr * r == pytest.approx(s * ls + c * ns, abs=1e-12)
        assert blp + bnr == pytest.approx(lp + nr, abs=1e-12)
        assert blp * bnr - blr * bnp == pytest.approx(lp * nr - lr * np_, abs=1e-12)
        assert moments_to_body(a, 0.3, 0.0) == pytest.approx((0.3 * c, 0.3 * s), abs=1e-12)
    assert rates_to_body(0.0, lp, lr, np_, nr) == pytest.approx((lp, lr, np_, nr))


def test_lift_curve_slope_stall_and_stability_derivatives(aero):
    """Lifting-line lift slope plus tail, C_L saturating and falling past stall, and the signs
    of a statically and dynamically stable airframe with dihedral effect."""
    data = json.loads((DATA_DIR / "aero_default.json").read_text())
    ar = 3.7**2 / 0.76
    a_w = 2 * math.pi / (1 + 2 * math.pi / (math.pi * 0.95 * ar))
    cl = [aero.coefficients(math.radians(a), 0, 0, 0, 0, 0, 0, 0)[2] for a in range(0, 31)]
    slope = (cl[4] - cl[0]) / math.radians(4)
    assert a_w < slope < a_w + 0.6  # wing plus horizontal tail (about 0.4 per rad)
    peak = int(np.argmax(cl))
    assert 9 <= peak <= 15
    assert 1.1 < max(cl) < 1.6
    assert cl[peak + 6] < 0.6 * max(cl)  # falls past the stall angle ...
    assert max(cl[peak + 6:]) < 0.8 * max(cl)  # ... and stays down (flat plate) to 30 deg
    cm = [aero.coefficients(math.radians(a), 0, 0, 0, 0, 0, 0, 0)[4] for a in (4, 10)]
    assert cm[1] < cm[0]  # Cm_alpha < 0: statically stable in pitch
    d = data["derivatives"]
    assert d["Cn_beta"] > 0 and d["Cl_beta"] < 0 and d["CY_beta"] < 0
    assert d["Cl_p"] < 0 and d["Cm_q"] < 0 and np.all(np.asarray(d["Cn_r"]) < 0)
    assert d["Cm_de"] < 0 and d["Cn_dr"] < 0 and d["CY_dr"] > 0 and d["CL_de"] > 0
    cd = [aero.coefficients(math.radians(a), 0, 0, 0, 0, 0, 0, 0)[0] for a in (0, 10, 20, 90)]
    assert cd[0] < cd[1] < cd[2] < cd[3] and cd[3] > 1.5  # flat plate beyond stall


def test_a_user_data_file_replaces_the_default(aero, tmp_path):
    """A data file with its own tables (a derivative given over alpha) is used as written."""
    data = json.loads((DATA_DIR / "aero_default.json").read_text())
    n = len(data["alpha_deg"])
    data["derivatives"]["Cn_dr"] = [-0.06] * n
    path = tmp_path / "my_aircraft.json"
    path.write_text(json.dumps(data))
    mine = AeroData.load(str(path))
    base = aero.coefficients(0.1, 0, 0, 0, 0, 0, 0, 0.1)[5]
    assert mine.coefficients(0.1, 0, 0, 0, 0, 0, 0, 0.1)[5] == pytest.approx(
        base + (-0.06 - data_value(aero, "Cn_dr")) * 0.1)
    del data["static"]["CL"]
    path.write_text(json.dumps(data))
    with pytest.raises(AeroDataError, match=r"my_aircraft\.json.*CL"):
        AeroData.load(str(path))
    with pytest.raises(AeroDataError, match="reference b"):
        aero.check_reference(0.76, 3.0, 0.22)


def data_value(aero, name):
    return aero.derivative(name, 0.1)


# ------------------------------------------------------------------ rotors

def test_hover_thrust_is_the_root_of_momentum_equals_blade_element():
    """In hover eqs (2)-(4) reduce to a quadratic in v_i; solve_rotor finds its positive root."""
    p = RotorParams()
    rho, om = 1.225, 4000 * RPM
    k = rho * p.lift_slope * p.blades * p.chord * p.radius / 4
    tip = om * p.radius
    a, b, c = 2 * rho * p.disk_area, k * tip, -k * (2 / 3) * tip**2 * (p.theta0 + 0.75 * p.theta1)
    vi = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    t, v = solve_rotor(0.0, 0.0, 0.0, om, rho, p)
    assert float(v) == pytest.approx(vi, rel=1e-9)
    assert float(t) == pytest.approx(a * vi * vi, rel=1e-9)


def test_thrust_scales_with_density_and_induced_velocity_does_not():
    """Both sides of eqs (3)-(4) are proportional to rho."""
    p = RotorParams()
    t1, v1 = solve_rotor(35.0, 3.0, 4.0, 3000 * RPM, 1.225, p)
    t2, v2 = solve_rotor(35.0, 3.0, 4.0, 3000 * RPM, 1.0, p)
    assert float(v1) == pytest.approx(float(v2), rel=1e-9)
    assert float(t2) == pytest.approx(float(t1) / 1.225, rel=1e-9)


def test_windmilling_rotor_is_driven_by_the_air():
    """Flow up through a slow rotor at speed (v_z > v_i) makes eq (5)'s torque negative."""
    p = RotorParams()
    vx, vz = 40 * math.cos(math.radians(8)), 40 * math.sin(math.radians(8))
    t, v = solve_rotor(vx, 0.0, vz, 1000 * RPM, 1.225, p)
    assert float(v) < vz
    assert float(rotor_torque(t, v, vx, 0.0, vz, 1000 * RPM, 1.225, p)) < 0.0


def test_tables_agree_with_a_direct_solve_within_one_percent(rotor_tables):
    """Over forward flight (v_h >= 10 m/s) and hover/climb, 1000-5000 rpm, |T| > 10 N."""
    p = RotorParams()
    rng = np.random.default_rng(11)
    n = 6000
    for vx_lo, vx_hi, vy_hi, vz_lo, vz_hi in ((10, 70, 20, -30, 30), (0, 10, 10, -30, 0)):
        vp = np.column_stack([rng.uniform(vx_lo, vx_hi, n), rng.uniform(-vy_hi, vy_hi, n),
                              rng.uniform(vz_lo, vz_hi, n)])
        om = rng.uniform(1000, 5000, n) * RPM
        h = float(rng.uniform(0, 1000))
        t_tab, _ = rotor_tables.lookup(vp, om, h)
        t_dir, _ = solve_rotor(vp[:, 0], vp[:, 1], vp[:, 2], om, density(h), p)
        sig = np.abs(t_dir) > 10.0
        assert sig.sum() > n / 2
        assert np.max(np.abs(t_tab - t_dir)[sig] / np.abs(t_dir[sig])) < 0.01


def test_rotor_tables_are_read_once_per_process_and_cannot_be_written(rotor_tables):
    """load_or_build hands every instance of a process the same tables (read once), refuses a
    write to them, and reads another file (another FMU's copy) on its own."""
    import shutil

    from fmus.common import rotor
    from orchestrator import build

    path = build.rotor_table_file(build.BUILD_DIR / "cache")
    first = rotor.load_or_build(path, rotor_tables.params)
    assert rotor.load_or_build(path, rotor_tables.params) is first
    assert np.array_equal(first.thrust, rotor_tables.thrust)
    with pytest.raises(ValueError, match="read-only"):
        first.thrust[0, 0, 0, 0, 0] = 1.0
    copy = build.BUILD_DIR / "cache" / "tables_copy_for_test.npz"
    try:
        shutil.copy(path, copy)
        other = rotor.load_or_build(copy, rotor_tables.params)
        assert other is not first and np.array_equal(other.thrust, first.thrust)
    finally:
        copy.unlink(missing_ok=True)


def test_rotor_moments_follow_eq_10_and_the_spin_directions(rotor_tables):
    """One rotor at a time: r x F of its thrust, and the reaction torque -spin Q about z."""
    layout = RotorLayout()
    rs = RotorSet(rotor_tables, layout)
    for i, (pos, spin) in enumerate(zip(layout.positions(), layout.spins, strict=True)):
        om = [0.0] * 4
        om[i] = 4000 * RPM
        thrust, torque, m, _ = rs.forces((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), om, 0.0, 1.225)
        assert thrust[i] > 50.0 and torque[i] > 0.0
        assert all(thrust[j] == 0.0 and torque[j] == 0.0 for j in range(4) if j != i)
        expected = np.cross(pos, (0.0, 0.0, -thrust[i]))
        expected[2] = -spin * torque[i]
        assert np.allclose(m, expected, rtol=1e-12, atol=1e-12)
    stopped = rs.forces((40.0, 0.0, 5.0), (0.1, 0.2, 0.3), [0.0] * 4, 0.0, 1.225)
    assert not any(np.any(part) for part in stopped)


def test_edgewise_loads_are_the_blade_element_integrals():
    """H and M of rotor.edgewise_loads against a direct quadrature over radius and azimuth of
    the blade elements: lift 1/2 rho a c (theta U_T^2 - U_P U_T), profile drag
    1/2 rho c C_d0 U_T^2, U_T = Omega r + V sin(psi); H = mean of b * int (drag + lift U_P/U_T)
    sin(psi) dr, M = mean of b * int lift r sin(psi) dr. Zero without edgewise speed or spin."""
    from fmus.common.rotor import edgewise_loads

    p = RotorParams()
    rho, omega, vx, vy, vz, v_i = 1.2, 4000 * RPM, 30.0, -8.0, 2.0, 5.5
    speed, u_p = math.hypot(vx, vy), v_i - vz
    r = np.linspace(0.0, p.radius, 2001)
    psi = np.linspace(0.0, 2.0 * math.pi, 721)[:-1]
    rr, pp = np.meshgrid(r, psi)
    theta = p.theta0 + p.theta1 * rr / p.radius
    u_t = omega * rr + speed * np.sin(pp)
    lift = 0.5 * rho * p.lift_slope * p.chord * (theta * u_t**2 - u_p * u_t)
    inplane = 0.5 * rho * p.chord * p.cd0 * u_t**2 + \
        0.5 * rho * p.lift_slope * p.chord * (theta * u_t * u_p - u_p**2)  # lift * U_P / U_T
    h = p.blades * np.trapezoid(inplane * np.sin(pp), r, axis=1).mean()
    m = p.blades * np.trapezoid(lift * rr * np.sin(pp), r, axis=1).mean()
    drag, roll = edgewise_loads(vx, vy, vz, v_i, omega, rho, p)
    assert drag == pytest.approx(h, rel=1e-6) and roll == pytest.approx(m, rel=1e-6)
    assert drag > 0.0 and roll > 0.0
    assert edgewise_loads(0.0, 0.0, -3.0, v_i, omega, rho, p) == (0.0, 0.0)
    assert edgewise_loads(vx, vy, vz, v_i, 0.0, rho, p) == (0.0, 0.0)


def test_edgewise_loads_roll_towards_the_retreating_side(rotor_tables):
    """A rotor turning counter-clockwise seen from above (spin -1, as a US helicopter's) moving
    forward advances on the right: its hub moment rolls left (negative), its drag points aft;
    the clockwise rotor rolls right. Four rotors at one speed cancel the rolling moments
    (diagonal pairs turn opposite ways) and the symmetric drags give no yaw. Off by default."""
    layout = RotorLayout()
    on = RotorSet(rotor_tables, layout, edgewise=True)
    v_rel = (40.0, 0.0, 0.0)
    for i in range(4):
        om = [0.0] * 4
        om[i] = 4000 * RPM
        _, _, m, f = on.forces(v_rel, (0.0, 0.0, 0.0), om, 0.0, 1.225)
        _, _, m_off, f_off = RotorSet(rotor_tables, layout).forces(v_rel, (0.0, 0.0, 0.0), om,
                                                                    0.0, 1.225)
        assert f_off == (0.0, 0.0) and not np.allclose(m, m_off)
        assert f[0] < 0.0 and f[1] == 0.0
        assert np.sign(m[0] - m_off[0]) == layout.spins[i]  # spin -1 rolls left
        y = layout.positions()[i][1]
        assert m[2] - m_off[2] == pytest.approx(-y * f[0], rel=1e-12)  # r x F of the drag
    _, _, m, f = on.forces(v_rel, (0.0, 0.0, 0.0), [4000 * RPM] * 4, 0.0, 1.225)
    _, _, m_off, _ = RotorSet(rotor_tables, layout).forces(v_rel, (0.0, 0.0, 0.0),
                                                           [4000 * RPM] * 4, 0.0, 1.225)
    assert np.allclose(m, m_off, atol=1e-9) and f[0] < 0.0


def test_gyroscopic_moment_of_eq_7(rotor_tables):
    """Eq (7) is -w x (0, 0, spin J_P Omega), and RotorSet adds it for every spinning rotor."""
    rates = np.array([0.3, -0.5, 0.8])
    om = 4000 * RPM
    p = RotorParams()
    for spin in (-1.0, 1.0):
        expected = -np.cross(rates, (0.0, 0.0, spin * p.inertia * om))
        assert np.allclose(gyroscopic_moment(*rates, spin, om, p), expected, atol=1e-15)
    layout = RotorLayout()
    speeds = [om, 0.5 * om, 0.8 * om, 0.3 * om]
    with_inertia = RotorSet(rotor_tables, layout)
    without = RotorSet(rotor_tables, layout)
    without.params = dataclasses.replace(p, inertia=0.0)
    _, _, m1, _ = with_inertia.forces((30.0, 1.0, 3.0), tuple(rates), speeds, 50.0, 1.2)
    _, _, m0, _ = without.forces((30.0, 1.0, 3.0), tuple(rates), speeds, 50.0, 1.2)
    h = sum(s * p.inertia * w for s, w in zip(layout.spins, speeds, strict=True))
    assert np.allclose(np.subtract(m1, m0), -np.cross(rates, (0.0, 0.0, h)), atol=1e-12)


def test_motor_lag_and_rotors_never_reverse(aero, rotor_tables):
    """Omega follows its command with the first-order lag (63.2 % at tau); a zero command
    decays towards zero without going negative."""
    ac = model(aero, rotor_tables, aero_enabled=False)
    x = initial_state((0.0, 0.0, -2000.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    cmd = 3000 * RPM
    u = Inputs(rotor_cmd=(cmd, cmd, cmd, cmd))
    for _ in range(5):  # tau = 0.05 s at 10 ms
        x = ac.step(x, u, 0.01)
    assert x[16] == pytest.approx(cmd * (1 - math.exp(-1.0)), rel=1e-4)  # RK4 at h = tau / 5
    for _ in range(100):
        x = ac.step(x, Inputs(), 0.01)
    assert 0.0 <= min(x[16:20]) and max(x[16:20]) < 1.0


# ------------------------------------------------------------------ actuators

def test_surface_rate_and_deflection_limits_and_stuck_rudder(aero):
    """Servos move at most at their rate limit, stop at their deflection limit, and a stuck
    rudder stays at its stuck angle whatever it is commanded."""
    p = AircraftParams()
    ac = model(aero, aero_enabled=False, rotors_enabled=False)
    x = initial_state((0.0, 0.0, -2000.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    u = Inputs(rudder_cmd=math.radians(40.0), elevator_cmd=math.radians(-2.0))
    x1 = ac.step(x, u, 0.01)
    assert x1[15] <= p.servo_rate * 0.01 * (1 + 1e-9)
    for _ in range(100):
        x1 = ac.step(x1, u, 0.01)
    assert x1[15] == pytest.approx(p.rudder_limit, rel=1e-9)
    assert x1[14] == pytest.approx(math.radians(-2.0), rel=1e-6)
    stuck = Inputs(rudder_cmd=math.radians(10.0), rudder_stuck=True, rudder_stuck_angle=0.0)
    for _ in range(50):
        x1 = ac.step(x1, stuck, 0.01)
        assert x1[15] == 0.0


def test_aircraft_integration_converges_with_the_substep(aero, rotor_tables):
    """One RK4 step per 10 ms is converged: 5 s of tethered crosswind flight, rudder and rotors
    working, agree with 8 sub-steps to millimetres and 5e-4 rad/s."""
    def fly(substeps, rotors):
        ac = model(aero, rotor_tables)
        q = quat.from_euler(0.8, 0.1, -1.8)
        x = initial_state((150.0, 0.0, -135.0), (34.0, 7.8, -4.3), q,
                          deflections=(0.0, math.radians(-5), 0.0))
        for _ in range(500):
            p = np.array(x[0:3])
            pull = tuple(-700.0 * p / np.linalg.norm(p))
            u = Inputs(tether_force=pull, wind=(12.0, 0.0, 0.0), elevator_cmd=math.radians(-5),
                       rudder_cmd=math.radians(6), rotor_cmd=rotors)
            x = ac.step(x, u, 0.01, substeps)
        return np.array(x)

    for rotors in ((0.0,) * 4, (5000 * RPM, 5000 * RPM, 1000 * RPM, 1000 * RPM)):
        coarse, fine = fly(1, rotors), fly(8, rotors)
        assert np.linalg.norm(coarse[0:3] - fine[0:3]) < 5e-3
        assert np.abs(coarse[10:13] - fine[10:13]).max() < 5e-4


def test_standard_atmosphere_density():
    """ISA densities at sea level, 1, 5 and 11 km (ISO 2533 table) and 20 km (stratosphere)."""
    # the table is in geometric altitude, the formula in geopotential: 0.08 % apart at 5 km
    for h, rho in ((0.0, 1.2250), (1000.0, 1.1117), (5000.0, 0.73643), (11000.0, 0.36392),
                   (20000.0, 0.088035)):
        assert density(h) == pytest.approx(rho, rel=1.5e-3)


# ------------------------------------------------------------------ forces in the equations

def test_rate_damping_moments_are_the_derivatives_times_the_normalised_rates(aero):
    """Eq (9) with a body rate alone (V 30 m/s along x, alpha = beta = 0): the moment it adds
    is qbar S b C_l,p p b / 2V (and C_n,p for yaw), qbar S c C_m,q q c / 2V, qbar S b C_n,r r
    b / 2V (and C_l,r for roll), and each opposes its own rate."""
    P = AircraftParams()
    ac = model(aero, rotors_enabled=False)
    V, h = 30.0, 100.0
    qbar = 0.5 * density(h) * V * V

    def moment(rates):
        x = initial_state((0.0, 0.0, -h), (V, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), rates=rates)
        return np.array(ac.evaluate(x, Inputs(), detail=True)[1].aero_moment)

    m0 = moment((0.0, 0.0, 0.0))
    d = {k: aero.derivative(k, 0.0) for k in ("Cl_p", "Cn_p", "Cm_q", "Cl_r", "Cn_r")}
    rate = 0.5
    roll = moment((rate, 0.0, 0.0)) - m0
    pitch = moment((0.0, rate, 0.0)) - m0
    yaw = moment((0.0, 0.0, rate)) - m0
    hat_b, hat_c = rate * P.b / (2 * V), rate * P.c / (2 * V)
    assert roll == pytest.approx(qbar * P.S * P.b * hat_b * np.array(
        [d["Cl_p"], 0.0, d["Cn_p"]]), rel=1e-9, abs=1e-9)
    assert pitch == pytest.approx([0.0, qbar * P.S * P.c * hat_c * d["Cm_q"], 0.0],
                                  rel=1e-9, abs=1e-9)
    assert yaw == pytest.approx(qbar * P.S * P.b * hat_b * np.array(
        [d["Cl_r"], 0.0, d["Cn_r"]]), rel=1e-9, abs=1e-9)
    assert roll[0] < 0.0 and pitch[1] < 0.0 and yaw[2] < 0.0  # damping


def test_rotor_thrust_lifts_along_minus_z_body(aero, rotor_tables):
    """Level and at rest, aerodynamics off, four equal rotor speeds: dW/dt = g - sum(T) / m
    (thrust along -z body, up), and no moment from equal thrusts."""
    ac = model(aero, rotor_tables, aero_enabled=False)
    x = initial_state((0.0, 0.0, -50.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    x[16:20] = [3000 * RPM] * 4
    dx, det = ac.evaluate(x, Inputs(rotor_cmd=(3000 * RPM,) * 4), detail=True)
    assert sum(det.thrust) > 100.0
    assert dx[5] == pytest.approx(G - sum(det.thrust) / AircraftParams().mass, rel=1e-12)
    assert dx[3] == pytest.approx(0.0, abs=1e-12) and dx[4] == pytest.approx(0.0, abs=1e-12)
    assert det.rotor_moment[:2] == pytest.approx((0.0, 0.0), abs=1e-9)


def test_the_tether_force_in_frame_a_accelerates_the_aircraft_along_it(aero):
    """At rest, rolled, pitched and yawed, aerodynamics and rotors off: the body-axis
    acceleration rotated to frame A is F_t / m + (0, 0, g) for a force F_t given in frame A."""
    ac = model(aero, aero_enabled=False, rotors_enabled=False)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = quat_of(rng.normal(size=3), rng.uniform(-math.pi, math.pi))
        force = rng.normal(size=3) * 300.0
        x = initial_state((0.0, 0.0, -100.0), (0.0, 0.0, 0.0), q)
        dx, _ = ac.evaluate(x, Inputs(tether_force=tuple(force)))
        accel_a = quat.rotate(q, tuple(dx[3:6]))
        assert accel_a == pytest.approx(force / AircraftParams().mass + [0.0, 0.0, G],
                                        rel=1e-12, abs=1e-12)


def test_a_wind_from_the_side_is_sideslip_of_the_right_sign(aero):
    """Nose along Y_A (yaw +90 deg), flying at 20 m/s along it, wind 10 m/s along X_A, which
    is the aircraft's -y body axis: relative to the air it moves at (20, +10, 0) m/s in body
    axes, so V = sqrt(500) m/s, alpha = 0 and beta = asin(10 / V) > 0."""
    ac = model(aero, rotors_enabled=False)
    x = initial_state((0.0, 0.0, -100.0), (20.0, 0.0, 0.0), quat_of((0, 0, 1), math.pi / 2))
    _, det = ac.evaluate(x, Inputs(wind=(10.0, 0.0, 0.0)), detail=True)
    assert det.airspeed == pytest.approx(math.sqrt(500.0))
    assert det.beta == pytest.approx(math.asin(10.0 / math.sqrt(500.0)))
    assert det.alpha == pytest.approx(0.0, abs=1e-12)


# ------------------------------------------------------------------ rotor kinematics, power

def test_hub_velocities_are_v_plus_omega_cross_r_and_rotors_damp_roll_and_pitch(
        rotor_tables):
    """Eq (1) against numpy's cross product for random rates; equal rotor speeds with a roll
    (pitch) rate give a rotor moment against it: the side moving down meets more air."""
    from fmus.common.rotor import hub_velocities

    layout = RotorLayout()
    rng = np.random.default_rng(2)
    for _ in range(10):
        v, w = rng.normal(size=3) * 10.0, rng.normal(size=3)
        expected = [v + np.cross(w, r) for r in np.array(layout.positions())]
        assert hub_velocities(tuple(v), tuple(w), layout) == pytest.approx(np.array(expected))
    rs = RotorSet(rotor_tables, layout)
    om = [3000 * RPM] * 4
    for axis in (0, 1):
        rates = [0.0, 0.0, 0.0]
        rates[axis] = 0.5
        _, _, m, _ = rs.forces((0.0, 0.0, 0.0), tuple(rates), om, 50.0, density(50.0))
        assert m[axis] < 0.0, (axis, m)


def test_profile_torque_in_hover_is_the_blade_element_integral():
    """Eq (5) in hover: Q Omega = T v_i + b integral_0^R 1/2 rho c C_d0 (Omega r)^3 dr, the
    integral by quadrature."""
    prm = RotorParams()
    rho, omega = 1.225, 4000 * RPM
    thrust, v_i = solve_rotor(0.0, 0.0, 0.0, omega, rho, prm)
    r = np.linspace(0.0, prm.radius, 20001)
    integrand = 0.5 * rho * prm.chord * prm.cd0 * (omega * r) ** 3
    profile = prm.blades * float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(r)))
    q = rotor_torque(thrust, v_i, 0.0, 0.0, 0.0, omega, rho, prm)
    assert q * omega == pytest.approx(thrust * v_i + profile, rel=1e-6)


def test_euler_angles_round_trip_and_compose_yaw_pitch_roll():
    """from_euler(roll, pitch, yaw) is the 3-2-1 product q_z(yaw) q_y(pitch) q_x(roll), and
    to_euler inverts it (the closed loop's initial attitude comes from these)."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        pitch = rng.uniform(-1.5, 1.5)
        q = quat.from_euler(roll, pitch, yaw)
        product = quat.multiply(quat.multiply(quat.axis_angle((0, 0, 1), yaw),
                                              quat.axis_angle((0, 1, 0), pitch)),
                                quat.axis_angle((1, 0, 0), roll))
        assert q == pytest.approx(product, abs=1e-12)
        assert quat.to_euler(q) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_sideslip_deflections_and_pitch_rate_push_and_turn_the_right_way(aero):
    """Eqs (8)-(9) through the model, each effect against level flight at alpha = 0 (30 m/s,
    100 m), where wind and body axes differ by beta alone (independent of wind_to_body):
    - sideslip beta > 0 (the air from the right): side force to the left (C_Y,beta < 0), roll
      to the left (dihedral, C_l,beta < 0), nose to the right into the air (C_n,beta > 0);
    - rudder +: side force to the right, yaw to the left, roll to the right;
    - elevator + (trailing edge down): more lift (up, -z body), nose down;
    - pitch rate: more lift (C_L,q > 0); roll and yaw rates: the side force of C_Y,p, C_Y,r;
    - aileron: roll and yaw of C_l,da and C_n,da;
    each of the size C qbar S (b or c) times the angle or normalised rate, and the
    surface_moment output is the deflection terms alone."""
    ac = model(aero, rotors_enabled=False)
    P = AircraftParams()
    V, h = 30.0, 100.0
    qs = 0.5 * density(h) * V * V * P.S
    d = {k: aero.derivative(k, 0.0) for k in (
        "CY_beta", "Cl_beta", "Cn_beta", "CY_dr", "Cl_dr", "Cn_dr", "CL_de", "Cm_de", "CL_q",
        "Cl_da", "Cn_da")}
    assert d["CY_beta"] < 0 < d["Cn_beta"] and d["Cl_beta"] < 0
    assert d["CY_dr"] > 0 > d["Cn_dr"] and d["Cl_dr"] > 0
    assert d["CL_de"] > 0 > d["Cm_de"] and d["CL_q"] > 0

    def loads(velocity=(V, 0.0, 0.0), rates=(0.0, 0.0, 0.0), deflections=(0.0, 0.0, 0.0)):
        x = initial_state((0.0, 0.0, -h), velocity, (1.0, 0.0, 0.0, 0.0), rates, deflections)
        det = ac.evaluate(x, Inputs(), detail=True)[1]
        return np.array(det.aero_force), np.array(det.aero_moment), np.array(
            det.surface_moment)

    f0, m0, s0 = loads()
    assert s0 == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    drag = -f0[0]
    beta = 0.05  # the air from the right: the aircraft moves to the right through it
    f, m, _ = loads(velocity=(V * math.cos(beta), V * math.sin(beta), 0.0))
    side = qs * d["CY_beta"] * beta
    # body y = sin(beta) x_wind + cos(beta) y_wind, x_wind = -drag (C_D depends on alpha)
    assert f[1] == pytest.approx(-math.sin(beta) * drag + math.cos(beta) * side, rel=1e-9)
    assert f[1] < 0.0
    assert m - m0 == pytest.approx([qs * P.b * d["Cl_beta"] * beta, 0.0,
                                    qs * P.b * d["Cn_beta"] * beta], rel=1e-3, abs=1e-9)
    assert m[0] - m0[0] < 0.0 < m[2] - m0[2]
    dr = math.radians(5.0)
    f, m, s = loads(deflections=(0.0, 0.0, dr))
    assert f - f0 == pytest.approx([0.0, qs * d["CY_dr"] * dr, 0.0], rel=1e-9, abs=1e-9)
    rudder = np.array([qs * P.b * d["Cl_dr"] * dr, 0.0, qs * P.b * d["Cn_dr"] * dr])
    assert m - m0 == pytest.approx(rudder, rel=1e-9, abs=1e-9)
    assert s == pytest.approx(rudder, rel=1e-9, abs=1e-9)
    assert f[1] - f0[1] > 0.0 and m[2] - m0[2] < 0.0 < m[0] - m0[0]
    de = math.radians(3.0)
    f, m, s = loads(deflections=(0.0, de, 0.0))
    assert f - f0 == pytest.approx([0.0, 0.0, -qs * d["CL_de"] * de], rel=1e-9, abs=1e-9)
    assert m - m0 == pytest.approx([0.0, qs * P.c * d["Cm_de"] * de, 0.0], rel=1e-9, abs=1e-9)
    assert s == pytest.approx([0.0, qs * P.c * d["Cm_de"] * de, 0.0], rel=1e-9, abs=1e-9)
    assert f[2] - f0[2] < 0.0 and m[1] - m0[1] < 0.0
    rate = 0.3
    f, _, _ = loads(rates=(0.0, rate, 0.0))
    assert f[2] - f0[2] == pytest.approx(-qs * d["CL_q"] * rate * P.c / (2 * V), rel=1e-9)
    for axis, name in ((0, "CY_p"), (2, "CY_r")):  # the side force of roll and yaw rates
        rates = [0.0, 0.0, 0.0]
        rates[axis] = rate
        f, _, _ = loads(rates=tuple(rates))
        side_rate = qs * aero.derivative(name, 0.0) * rate * P.b / (2 * V)
        assert abs(side_rate) > 0.1
        assert f - f0 == pytest.approx([0.0, side_rate, 0.0], rel=1e-9, abs=1e-9), name
    da = math.radians(4.0)
    _, m, s = loads(deflections=(da, 0.0, 0.0))
    aileron = np.array([qs * P.b * d["Cl_da"] * da, 0.0, qs * P.b * d["Cn_da"] * da])
    assert m - m0 == pytest.approx(aileron, rel=1e-9, abs=1e-9)
    assert s == pytest.approx(aileron, rel=1e-9, abs=1e-9)


def test_the_hamilton_product_composes_the_rotations():
    """R(a * b) = R(a) R(b) for general rotations (Rodrigues matrices, independent of the
    quaternion code), and Hamilton's rules i j = k, j k = i, k i = j."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        axes, angles = rng.normal(size=(2, 3)), rng.uniform(-math.pi, math.pi, size=2)
        product = quat.multiply(quat_of(axes[0], angles[0]), quat_of(axes[1], angles[1]))
        expected = rodrigues(axes[0], angles[0]) @ rodrigues(axes[1], angles[1])
        for k, column in enumerate(np.eye(3)):
            assert quat.rotate(product, tuple(column)) == pytest.approx(expected[:, k],
                                                                        abs=1e-12)
    i, j, k = (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    assert quat.multiply(i, j) == k and quat.multiply(j, k) == i and quat.multiply(k, i) == j


@pytest.mark.parametrize("axis, angle", [
    ((0.3, -0.5, 0.8), 0.7),  # trace > 0
    ((1.0, 0.2, -0.3), 2.9),  # trace < 0, R_xx largest
    ((0.2, -1.0, 0.3), 2.9),  # R_yy largest
    ((-0.3, 0.2, 1.0), 2.9),  # R_zz largest
])
def test_quaternion_of_rotation_matrix_columns_on_every_branch(axis, angle):
    """from_matrix_columns (the initial attitude of orchestrator/initial.py) gives back the
    quaternion of a Rodrigues matrix, up to the sign that puts q0 >= 0, on all four branches
    of Shepperd's method."""
    R = rodrigues(axis, angle)
    q = quat.from_matrix_columns(tuple(R[:, 0]), tuple(R[:, 1]), tuple(R[:, 2]))
    assert q == pytest.approx(quat_of(axis, angle), abs=1e-12)


def test_profile_torque_in_edgewise_flow_is_the_blade_element_integral():
    """Eq (5) in edgewise flow: Q = T (v_i - v_z) / Omega + the profile drag's torque
    b mean_psi integral_0^R 1/2 rho c C_d0 U_T^2 r dr, U_T = Omega r + V sin(psi), by
    quadrature (= b rho c C_d0 R^2 / 8 ((Omega R)^2 + V^2): the shaft's share of the profile
    power)."""
    prm = RotorParams()
    rho, omega, vx, vy, vz = 1.1, 4500 * RPM, 35.0, -10.0, 3.0
    thrust, v_i = solve_rotor(vx, vy, vz, omega, rho, prm)
    r = np.linspace(0.0, prm.radius, 2001)
    psi = np.linspace(0.0, 2.0 * math.pi, 721)[:-1]
    rr, pp = np.meshgrid(r, psi)
    u_t = omega * rr + math.hypot(vx, vy) * np.sin(pp)
    profile = prm.blades * np.trapezoid(0.5 * rho * prm.chord * prm.cd0 * u_t**2 * rr, r,
                                        axis=1).mean()
    q = rotor_torque(thrust, v_i, vx, vy, vz, omega, rho, prm)
    assert q == pytest.approx(thrust * (v_i - vz) / omega + profile, rel=1e-6)


def test_in_steep_descent_the_solver_takes_the_normal_working_state():
    """Axial descent at 30 m/s, 2750 rpm (vortex-ring region): momentum = blade element,
    eqs (2)-(4), has several roots in v_i (found here by a dense scan); the solver returns
    the largest, with the net flow down through the disk (v_i > v_z), as documented."""
    prm = RotorParams()
    rho, omega, vz = 1.225, 2750 * RPM, 30.0
    v = np.linspace(-200.0, 200.0, 400001)
    k = rho * prm.lift_slope * prm.blades * prm.chord * prm.radius / 4.0
    tip = omega * prm.radius
    blade = k * ((vz - v) * tip + 2.0 / 3.0 * tip**2 * (prm.theta0 + 0.75 * prm.theta1))
    f = 2.0 * rho * prm.disk_area * np.abs(vz - v) * v - blade
    roots = v[:-1][np.sign(f[:-1]) != np.sign(f[1:])]
    assert len(roots) >= 2
    _, v_i = solve_rotor(0.0, 0.0, vz, omega, rho, prm)
    assert float(v_i) == pytest.approx(roots.max(), abs=2e-3) and v_i > vz


def test_the_rotors_in_plane_drag_decelerates_the_aircraft(aero, rotor_tables):
    """With the edgewise loads on, four rotors at 4000 rpm in level flight at 40 m/s (aero and
    gravity's x part off) change U_dot by -sum H_i / m_a, H_i of edgewise_loads at the hubs'
    v_i (a direct solve of eqs (2)-(4)), and V_dot by nothing."""
    from fmus.common.rotor import edgewise_loads

    x = initial_state((0.0, 0.0, -100.0), (40.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    x[16:20] = [4000 * RPM] * 4
    params = AircraftParams(aero_enabled=False)
    dx = {}
    for edgewise in (False, True):
        ac = AircraftModel(params, aero, RotorSet(rotor_tables, RotorLayout(), edgewise))
        dx[edgewise], _ = ac.evaluate(x, Inputs())
    rho, prm = density(100.0), rotor_tables.params
    _, v_i = solve_rotor(40.0, 0.0, 0.0, 4000 * RPM, rho, prm)
    drag, _ = edgewise_loads(40.0, 0.0, 0.0, float(v_i), 4000 * RPM, rho, prm)
    assert drag > 0.0
    assert dx[True][3] - dx[False][3] == pytest.approx(-4.0 * drag / params.mass, rel=0.02)
    assert dx[True][4] == pytest.approx(dx[False][4], abs=1e-12)
