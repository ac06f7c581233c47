"""Lumped-mass tether of section 2.1 (fmus/tether/model.py).

Frame A: X downwind, Z down, ground station at the origin, gravity along +Z. F_aircraft acts on the
aircraft, F_winch on the winch.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pytest

from fmus.tether.model import TetherModel, TetherParams, rest_length_for_tension

RHO = 1.225
ZERO = np.zeros(3)


def total_stiffness(p: TetherParams, length: float) -> float:
    """K_t = F_bar / (eps_bar l_t), paper section 2.1."""
    return p.breaking_load / (p.breaking_strain * length)


def continuous_catenary_sag(span: float, length: float) -> float:
    """Mid-span sag of an inextensible uniform chain, ends level: L = 2a sinh(S/2a)."""
    lo, hi = 1e-3 * span, 1e6 * span
    for _ in range(200):
        a = 0.5 * (lo + hi)
        if 2.0 * a * math.sinh(span / (2.0 * a)) > length:
            lo = a
        else:
            hi = a
    return a * (math.cosh(span / (2.0 * a)) - 1.0)


def lumped_catenary(span: float, length: float, p: TetherParams) -> np.ndarray:
    """Static node positions of N_t equal point masses joined by N_t + 1 elastic segments between
    level ends (independent of the model): the horizontal tension H is the same in every segment,
    the vertical one drops by one node weight at each node, and a segment of tension T is
    (1 + T/EA) times its rest length; H is found by shooting on the span."""
    n = p.n_nodes
    seg = n + 1
    s0 = length / seg
    w = p.mass_per_length * s0 * p.g  # weight of one node
    vertical = w * (n / 2.0 - np.arange(seg))  # >0: the segment descends (Z down)

    def geometry(h_tension):
        t = np.hypot(h_tension, vertical)
        s = s0 * (1.0 + t / p.axial_stiffness)
        return s * h_tension / t, s * vertical / t

    lo, hi = 1e-9, 1e9
    for _ in range(300):
        h_tension = math.sqrt(lo * hi)
        if geometry(h_tension)[0].sum() < span:
            lo = h_tension
        else:
            hi = h_tension
    dx, dz = geometry(h_tension)
    return np.column_stack([np.cumsum(dx)[:-1], np.zeros(n), np.cumsum(dz)[:-1]])


def rotate_about_x(pos: np.ndarray, angle: float) -> np.ndarray:
    """Rotate node positions about the X axis (the chord of a level span through the origin)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.column_stack([pos[:, 0], pos[:, 1] * c - pos[:, 2] * s,
                            pos[:, 1] * s + pos[:, 2] * c])


# ------------------------------------------------------------------------------ statics


def test_slack_tether_transfers_no_force():
    """A tether shorter than its unstretched length, at rest, carries no tension at all."""
    p = TetherParams(g=0.0, drag_enabled=False)
    model = TetherModel(p)
    length = 120.0
    end = np.array([60.0, 10.0, -80.0])
    end *= 0.9 * length / np.linalg.norm(end)
    model.straight(end, ZERO)
    nodes, fa, fw, tension, _, _ = model.segment_forces(model.pos, model.vel, end, ZERO, length,
                                                        0.0, ZERO, RHO)
    assert np.all(tension == 0.0)
    assert np.all(nodes == 0.0)
    assert np.all(fa == 0.0) and np.all(fw == 0.0)
    fa, fw = model.end_forces(end, ZERO, length, 0.0, ZERO, RHO)
    assert np.all(fa == 0.0) and np.all(fw == 0.0)
    # nor while it is being pulled straight: a slack segment's damper does not act (it would
    # pull with c_t,e times the elongation rate, 5 m/s here)
    outward = 5.0 * end / np.linalg.norm(end)
    _, fa, fw, tension, _, _ = model.segment_forces(model.pos, model.vel, end, outward, length,
                                                    0.0, ZERO, RHO)
    assert np.all(tension == 0.0) and np.all(fa == 0.0) and np.all(fw == 0.0)


def test_tether_cannot_push():
    """A just-taut tether whose end rushes towards the ground cannot push the aircraft away."""
    p = TetherParams(g=0.0, drag_enabled=False)
    model = TetherModel(p)
    length = 100.0
    e = np.array([0.6, 0.0, -0.8])
    end = e * length * (1.0 + 1e-4)  # spring alone would pull with EA 1e-4 = 13 N
    model.straight(end, ZERO)  # nodes at rest
    inward = -5.0 * e  # the damper alone would push with c_t,e * 5 m/s = 1650 N
    _, fa, fw, tension, _, _ = model.segment_forces(model.pos, model.vel, end, inward, length,
                                                    0.0, ZERO, RHO)
    assert np.all(tension >= 0.0)
    assert tension[-1] == 0.0  # the end segment goes slack instead of pushing
    fa, fw = model.end_forces(end, inward, length, 0.0, ZERO, RHO)
    assert np.allclose(fa, 0.0, atol=1e-12)
    # the first segment is still stretched and at rest: it pulls the winch towards the aircraft
    assert fw @ e > 0.0


@pytest.mark.parametrize("n_nodes", [4, 20])
@pytest.mark.parametrize("length", [100.0, 250.0])
def test_taut_straight_tether_pulls_with_total_stiffness(n_nodes, length):
    """A straight tether stretched by dL pulls both ends with K_t dL along the chord, any N_t."""
    p = TetherParams(n_nodes=n_nodes, g=0.0, drag_enabled=False)
    model = TetherModel(p)
    e = np.array([60.0, 20.0, -80.0])
    e /= np.linalg.norm(e)
    stretch = 0.5  # m
    end = e * (length + stretch)
    model.straight(end, ZERO)
    pull = total_stiffness(p, length) * stretch  # 667 N at 100 m, 267 N at 250 m
    fa, fw = model.end_forces(end, ZERO, length, 0.0, ZERO, RHO)
    np.testing.assert_allclose(fa, -pull * e, rtol=1e-9, atol=1e-9 * pull)  # towards the ground
    np.testing.assert_allclose(fw, pull * e, rtol=1e-9, atol=1e-9 * pull)  # towards the aircraft
    nodes, fa2, fw2, tension, _, _ = model.segment_forces(model.pos, model.vel, end, ZERO, length,
                                                          0.0, ZERO, RHO)
    np.testing.assert_allclose(tension, pull, rtol=1e-9)
    np.testing.assert_allclose(nodes, 0.0, atol=1e-9 * pull)  # evenly spread nodes are balanced
    np.testing.assert_allclose(fa2, fa, rtol=1e-12, atol=1e-12 * pull)
    np.testing.assert_allclose(fw2, fw, rtol=1e-12, atol=1e-12 * pull)


@pytest.mark.parametrize(("end_speed", "reel_speed"), [(2.0, 0.0), (0.0, 2.0), (3.0, 1.0)])
def test_damper_acts_on_the_elongation_rate(end_speed, reel_speed):
    """The pull is K_t dL + c_t (end speed - reel-out speed): the whole tether's dashpot."""
    p = TetherParams(g=0.0, drag_enabled=False)
    model = TetherModel(p)
    length, stretch = 150.0, 0.3
    e = np.array([0.0, 0.6, -0.8])
    end = e * (length + stretch)
    end_vel = end_speed * e
    model.straight(end, end_vel)  # uniform elongation: node speeds grow linearly along it
    pull = total_stiffness(p, length) * stretch + p.damping * (end_speed - reel_speed)
    fa, fw = model.end_forces(end, end_vel, length, reel_speed, ZERO, RHO)
    np.testing.assert_allclose(fa, -pull * e, rtol=1e-9, atol=1e-9 * pull)
    np.testing.assert_allclose(fw, pull * e, rtol=1e-9, atol=1e-9 * pull)
    tension = model.segment_forces(model.pos, model.vel, end, end_vel, length, reel_speed, ZERO,
                                   RHO)[3]
    np.testing.assert_allclose(tension, pull, rtol=1e-9)


def test_end_forces_balance_weight_at_rest():
    """At rest the aircraft and winch forces of a vertical tether sum to its weight, along +Z."""
    p = TetherParams(drag_enabled=False)
    model = TetherModel(p)
    end = np.array([0.0, 0.0, -100.0])  # aircraft 100 m straight above the ground station
    length = rest_length_for_tension(100.0, 100.0, p)
    model.straight(end, ZERO)
    for _ in range(200):  # 2 s; the chain's slowest axial mode decays at K_t,e / c_t,e ~ 45 1/s
        model.step(0.01, end, ZERO, length, 0.0, ZERO, RHO, 1)
    assert np.abs(model.vel).max() < 1e-9
    weight = p.mass_per_length * length * p.g  # 3 N
    fa, fw = model.end_forces(end, ZERO, length, 0.0, ZERO, RHO)
    # the tether pulls the aircraft down (+Z) and the winch up (-Z), nothing sideways
    assert fa[2] > 90.0 and fw[2] < -90.0
    np.testing.assert_allclose(fa[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(fw[:2], 0.0, atol=1e-12)
    # net external force on the tether at rest: -F_aircraft - F_winch + weight e_Z = 0, i.e. the
    # top carries the bottom's pull plus the whole weight
    np.testing.assert_allclose(fa + fw, [0.0, 0.0, weight], rtol=0.0, atol=1e-8)
    nodes = model.segment_forces(model.pos, model.vel, end, ZERO, length, 0.0, ZERO, RHO)[0]
    np.testing.assert_allclose(nodes, 0.0, atol=1e-8)


def test_drag_acts_on_the_normal_wind_only():
    """A straight tether at rest in wind takes drag 1/2 rho C_d d L W_n^2 along W_n, total."""
    p = TetherParams(g=0.0)
    model = TetherModel(p)
    end = np.array([0.0, 0.0, -101.0])  # vertical, stretched 1 m
    model.straight(end, ZERO)
    wind = np.array([12.0, 0.0, -5.0])  # the 5 m/s along the tether makes no drag
    nodes, fa, fw, _, _, _ = model.segment_forces(model.pos, model.vel, end, ZERO, 100.0, 0.0,
                                                  wind, RHO)
    # the tensions cancel in the sum; what is left is the total external (aerodynamic) force
    total = nodes.sum(axis=0) + fa + fw
    drag = 0.5 * RHO * p.drag_coefficient * p.diameter * 101.0 * 12.0**2
    np.testing.assert_allclose(total, [drag, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    # each end takes half a segment's share, downwind
    fa_end, fw_end = model.end_forces(end, ZERO, 100.0, 0.0, wind, RHO)
    share = drag / (2 * (p.n_nodes + 1))
    assert fa_end[0] == pytest.approx(share, rel=1e-12)
    assert fw_end[0] == pytest.approx(share, rel=1e-12)


def test_transverse_mode_frequency():
    """A taut tether's lowest transverse mode rings at 2 sqrt(T/(m s)) sin(pi/(2N+2)), undamped."""
    p = TetherParams(g=0.0, drag_enabled=False)
    n = p.n_nodes
    chord, tension = 100.0, 700.0
    length = rest_length_for_tension(chord, tension, p)
    model = TetherModel(p)
    end = np.array([chord, 0.0, 0.0])
    model.straight(end, ZERO)
    shape = np.sin(math.pi * np.arange(1, n + 1) / (n + 1))  # exact mode of the lumped string
    amplitude = 0.1  # m: the stretch it adds changes the tension by ~0.1 %
    model.pos[:, 1] = amplitude * shape
    node_mass = p.mass_per_length * length / (n + 1)
    omega = 2.0 * math.sqrt(tension / (node_mass * chord / (n + 1))) * math.sin(
        math.pi / (2 * (n + 1)))  # 14.9 rad/s
    h, substeps = 0.01, 8  # omega dt = 0.019: ROS2 phase error ~ 1.2 (omega dt)^2 = 4e-4
    mid = n // 2
    t, y = [], []
    for k in range(300):
        model.step(h, end, ZERO, length, 0.0, ZERO, RHO, substeps)
        t.append((k + 1) * h)
        y.append(model.pos[mid, 1])
    t, y = np.array(t), np.array(y)
    i = np.nonzero(np.sign(y[:-1]) != np.sign(y[1:]))[0]
    crossings = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    assert len(crossings) >= 10
    measured = math.pi / np.mean(np.diff(crossings))
    # 2e-3: the ROS2 phase error plus the 0.1 % stiffening, with a factor two to spare
    assert measured / omega == pytest.approx(1.0, abs=2e-3)
    # the transverse motion has no first-order damping (the damper is axial, drag is off)
    assert np.abs(y[-45:]).max() > 0.95 * amplitude * shape[mid]


# ------------------------------------------------------------------------------ hanging tether

SPAN, HANG_LENGTH = 100.0, 110.0


def _settle(model, end, length, t_max, quiet_time=2.0, quiet_speed=0.05, h=0.01):
    """Step with fixed ends until the fastest node has stayed below quiet_speed for quiet_time
    (a turning point of a swing does not count), or until t_max; returns (time, max speed over
    the last quiet_time)."""
    window = round(quiet_time / h)
    speeds = []
    for k in range(round(t_max / h)):
        model.step(h, end, ZERO, length, 0.0, ZERO, RHO, 1)
        assert np.all(np.isfinite(model.pos)), f"tether diverged at t = {(k + 1) * h:.2f} s"
        speeds.append(float(np.linalg.norm(model.vel, axis=1).max()))
        if len(speeds) >= window and max(speeds[-window:]) < quiet_speed:
            break
    return (k + 1) * h, max(speeds[-window:])


def _check_hanging(model, p, speed, max_speed=0.05):
    sag = float(model.pos[:, 2].max())
    assert speed < max_speed
    assert abs(sag / continuous_catenary_sag(SPAN, HANG_LENGTH) - 1.0) < 0.05
    # tighter: the lumped chain's own static equilibrium (20.03 m continuous, 19.92 m lumped)
    assert abs(sag / lumped_catenary(SPAN, HANG_LENGTH, p)[:, 2].max() - 1.0) < 5e-3
    assert np.abs(model.pos[:, 1]).max() < 0.05 * sag  # hangs in the vertical plane


def test_hanging_tether_settles_to_catenary():
    """A tether swung out of the vertical plane settles, under gravity, to the catenary's sag."""
    # Start from the lumped chain's equilibrium turned 0.5 rad about the chord: every segment
    # keeps its length (taut from the start) and gravity has to swing it back down. Drag (zero
    # wind) damps the swing; the thicker diameter only damps it faster, drag has no static effect.
    p = TetherParams(diameter=0.02)
    model = TetherModel(p)
    end = np.array([SPAN, 0.0, 0.0])
    model.pos = rotate_about_x(lumped_catenary(SPAN, HANG_LENGTH, p), 0.5)
    model.vel = np.zeros_like(model.pos)
    assert model.pos[:, 2].max() < 0.9 * continuous_catenary_sag(SPAN, HANG_LENGTH)
    _, speed = _settle(model, end, HANG_LENGTH, t_max=120.0)
    _check_hanging(model, p, speed)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_hanging_tether_released_slack_settles_to_catenary():
    """A slack tether released straight between level fixed ends settles to the catenary."""
    p = TetherParams(diameter=0.02)
    model = TetherModel(p)
    end = np.array([SPAN, 0.0, 0.0])
    model.straight(end, ZERO)  # 100 m chord, 110 m of tether: slack everywhere
    # it snaps taut at about 1 s; the sag is right by 40 s, but quadratic drag damps the last
    # centimetres per second of swing slowly, hence the longer run and looser quiet speed
    _, speed = _settle(model, end, HANG_LENGTH, t_max=300.0, quiet_speed=0.1)
    _check_hanging(model, p, speed, max_speed=0.1)


def elastic_catenary_tension(span: float, length: float, p: TetherParams) -> float:
    """Horizontal tension H of a uniform elastic cable of unstretched ``length`` between level
    ends ``span`` apart (Irvine, Cable Structures, 1981, eq. 2.15 with level supports):
    span = H L / EA + (2 H / w) asinh(w L / (2 H)), w the weight per unit unstretched length."""
    w, ea = p.mass_per_length * p.g, p.axial_stiffness
    lo, hi = 1e-6, 1e6
    for _ in range(200):
        h = math.sqrt(lo * hi)
        if h * length / ea + 2.0 * h / w * math.asinh(w * length / (2.0 * h)) > span:
            hi = h
        else:
            lo = h
    return h


def model_statics(p: TetherParams, span: float, length: float) -> tuple[np.ndarray, np.ndarray,
                                                                        np.ndarray]:
    """Nodes where the model's own node forces vanish (Newton on segment_forces with the
    model's tangent stiffness, from a taut V between level ends); returns (F_aircraft,
    F_winch, largest residual node force)."""
    model = TetherModel(p)
    n, end = p.n_nodes, np.array([span, 0.0, 0.0])
    half = 0.515 * length  # each leg of the V: every segment 3 % long, taut
    depth = math.sqrt(half**2 - (span / 2.0) ** 2)
    s = np.arange(1, n + 1) / (n + 1) * 2.0 * half
    up = np.abs(s - half) / half  # 1 at the ends, 0 at the V's point
    pos = np.column_stack([span / 2.0 * (1.0 + np.sign(s - half) * up), np.zeros(n),
                           depth * (1.0 - up)])
    still = np.zeros_like(pos)

    def forces(x):
        return model.segment_forces(x, still, end, ZERO, length, 0.0, ZERO, RHO)

    for _ in range(100):
        f, _, _, tension, e, seg_len = forces(pos)
        if np.abs(f).max() < 1e-9:
            break
        stiffness = model._jacobians(tension, e, seg_len, length)[0]
        dx = np.linalg.solve(stiffness, -f.reshape(-1)).reshape(-1, 3)
        step = 1.0  # halved until the residual falls: the V is far from the catenary
        while np.linalg.norm(forces(pos + step * dx)[0]) >= np.linalg.norm(f) and step > 1e-6:
            step *= 0.5
        pos = pos + step * dx
    f, f_aircraft, f_winch, *_ = forces(pos)
    return f_aircraft, f_winch, np.abs(f).max()


def test_the_statics_converge_to_the_elastic_catenary_at_second_order():
    """The model's static chain between level ends 100 m apart with 101 m of tether (no wind)
    approaches the continuous elastic catenary as N_t grows: the ends carry half the weight
    each, whatever N_t, and the horizontal tension's error falls four-fold per doubling of
    N_t (second order; 0.4 % at the default N_t = 10, where H is 6.2 N)."""
    span, length = 100.0, 101.0
    errors = []
    for n in (5, 10, 20, 40):
        p = TetherParams(n_nodes=n, drag_enabled=False)
        f_aircraft, f_winch, residual = model_statics(p, span, length)
        assert residual < 1e-8
        half_weight = 0.5 * p.mass_per_length * length * p.g
        np.testing.assert_allclose([f_aircraft[2], f_winch[2]], half_weight, rtol=1e-9)
        assert f_aircraft[0] == pytest.approx(-f_winch[0], rel=1e-9)  # H is the same
        exact = elastic_catenary_tension(span, length, p)
        errors.append(abs(f_winch[0] - exact) / exact)
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    assert all(3.0 < r < 5.0 for r in ratios), (errors, ratios)
    assert errors[1] < 5e-3 and errors[-1] < 5e-4, errors


def test_energy_not_created_without_dissipation():
    """Without damping or drag, a swinging tether between fixed ends does not gain energy."""
    p = TetherParams(damping=0.0, drag_enabled=False)
    model = TetherModel(p)
    end = np.array([SPAN, 0.0, 0.0])
    rest = lumped_catenary(SPAN, HANG_LENGTH, p)
    model.pos, model.vel = rest, np.zeros_like(rest)
    e_rest = model.energy(end, HANG_LENGTH)  # static equilibrium: the minimum of the energy
    model.pos = rotate_about_x(rest, 0.5)  # lifted sideways: taut, and ~5 J above the minimum
    e0 = model.energy(end, HANG_LENGTH)
    excess0 = e0 - e_rest
    assert excess0 > 1.0
    h = 0.01
    energy = []
    for _ in range(round(60.0 / h)):
        model.step(h, end, ZERO, HANG_LENGTH, 0.0, ZERO, RHO, 1)
        energy.append(model.energy(end, HANG_LENGTH))
    energy = np.array(energy)
    # E has an arbitrary datum (ground level; the tether hangs below it, so E < 0), so the
    # tolerance is set on the disturbance energy E(0) - E_rest rather than on E(0). The exact
    # motion conserves E. ROS2 is A-stable (|R(i w h)| <= 1), so it cannot amplify any
    # linearised mode; the only admissible rise is the second-order truncation error of the
    # resolved swing, ~ (w h)^2 ~ (0.7 rad/s * 10 ms)^2 ~ 5e-5 of the swing energy. 1e-3 leaves a
    # factor 20 on that estimate and still catches any energy source (a wrong sign of a force or
    # a non-conservative force would add energy at O(1) rates).
    assert energy.max() <= e0 + 1e-3 * excess0
    # ...and the swing is not simply destroyed (numerical or spurious damping)
    assert energy[round(1.0 / h) - 1] - e_rest > 0.5 * excess0
    assert energy[-1] - e_rest > 0.5 * excess0


# ------------------------------------------------------------------------------ convergence

R_SPHERE, R_CIRCLE, SPEED, ELEVATION = 100.0, 40.0, 35.0, math.radians(40.0)
REEL_SPEED = 1.0
WIND = np.array([12.0, 0.0, 0.0])
H_COMM = 0.01


def circle_motion(t: float):
    """Exact end state: a 40 m circle flown at 35 m/s around a downwind axis 40 deg up, on a
    sphere about the ground station whose radius grows with the reel-out (the chord keeps pace
    with the rest length, so the tension stays ~700 N)."""
    axis = np.array([math.cos(ELEVATION), 0.0, -math.sin(ELEVATION)])
    u = np.array([math.sin(ELEVATION), 0.0, math.cos(ELEVATION)])
    w = np.array([0.0, 1.0, 0.0])
    omega = SPEED / R_CIRCLE
    centre = math.sqrt(R_SPHERE**2 - R_CIRCLE**2) * axis
    on_circle = centre + R_CIRCLE * (math.cos(omega * t) * u + math.sin(omega * t) * w)
    along = R_CIRCLE * omega * (-math.sin(omega * t) * u + math.cos(omega * t) * w)
    scale = 1.0 + REEL_SPEED * t / R_SPHERE
    return scale * on_circle, REEL_SPEED / R_SPHERE * on_circle + scale * along


def run_circle(substeps, h=H_COMM, t_end=3.0, t_from=2.5, extrapolate=True):
    """End forces (aircraft, winch; (k, 6)) at the communication points of [t_from, t_end] on a
    10 ms grid, each evaluated with the exact end state at that time, and the last tensions."""
    p = TetherParams(extrapolate_end=extrapolate)
    length0 = rest_length_for_tension(R_SPHERE, 700.0, p)
    model = TetherModel(p)
    model.straight(*circle_motion(0.0))
    per_record = round(H_COMM / h)
    out = []
    for k in range(round(t_end / h)):
        end, vel = circle_motion(k * h)
        model.step(h, end, vel, length0 + REEL_SPEED * k * h, REEL_SPEED, WIND, RHO, substeps)
        t = (k + 1) * h
        if (k + 1) % per_record == 0 and t >= t_from - 1e-9:
            end, vel = circle_motion(t)
            length = length0 + REEL_SPEED * t
            out.append(np.concatenate(model.end_forces(end, vel, length, REEL_SPEED, WIND, RHO)))
    tension = model.segment_forces(model.pos, model.vel, end, vel, length, REEL_SPEED, WIND,
                                   RHO)[3]
    return np.array(out), tension


def test_internal_step_converges_at_second_order():
    """The end forces converge with the ROS2 sub-step at second order on a looping, reeling end."""
    forces = {}
    for n in (1, 2, 4, 8, 32):
        forces[n], tension = run_circle(n)
        assert tension.min() > 400.0 and tension.max() < 1000.0  # taut throughout, ~700 N
    # Compared quantity: the mean end forces over 2.5-3 s (the impulse delivered to the aircraft
    # and the winch). Pointwise values also carry the stiff transient and the transverse ringing
    # that every communication step's jump in the end velocity (a h ~ 0.3 m/s) sets off; their
    # error is pre-asymptotic (~0.03 N, 4e-5 of the tension, at 4-16 sub-steps, the same with a
    # Jacobian rebuilt every sub-step) and would hide the order of the slow response.
    mean = {n: f.mean(axis=0) for n, f in forces.items()}
    errors = [float(np.abs(mean[n] - mean[32]).max()) for n in (1, 2, 4, 8)]
    assert errors[0] < 5.0  # one sub-step is already good to ~1 N of ~700 N
    assert all(a > b for a, b in itertools.pairwise(errors))
    assert errors[-1] > 1e-6  # all above round-off, so every ratio means something
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    assert min(ratios) > 2.5, ratios  # 2^2 = 4 for second order, 2 for first order


def test_the_mean_force_is_the_impulse_the_aircraft_end_received():
    """step(mean_force=True) returns (1/h) of the integral of the force on the aircraft over the
    step (the nodes' momentum balance), converging at second order in the sub-step to a
    256-point quadrature of the end force over the same end motion; the end-of-step value, the
    default output, misses the transient that the step's new end velocity sets off."""
    p = TetherParams()
    length0 = rest_length_for_tension(R_SPHERE, 700.0, p)
    model = TetherModel(p)
    model.straight(*circle_motion(0.0))
    for k in range(250):  # 2.5 s on the loop, so the tether has its shape
        end, vel = circle_motion(k * H_COMM)
        model.step(H_COMM, end, vel, length0 + REEL_SPEED * k * H_COMM, REEL_SPEED, WIND, RHO, 4)
    end, vel = circle_motion(2.5)
    length = length0 + REEL_SPEED * 2.5

    def at(m: TetherModel, t: float) -> np.ndarray:  # force on the aircraft, end moving linearly
        return m.end_forces(end + t * vel, vel, length + t * REEL_SPEED, REEL_SPEED, WIND, RHO)[0]

    fine, n = copy.deepcopy(model), 256
    dt = H_COMM / n
    samples = [at(fine, 0.0)]
    for j in range(n):
        fine.step(dt, end + j * dt * vel, vel, length + j * dt * REEL_SPEED, REEL_SPEED, WIND,
                  RHO, 1)
        samples.append(at(fine, (j + 1) * dt))
    impulse = np.trapezoid(np.array(samples), dx=dt, axis=0)
    errors = {}
    for substeps in (4, 16):
        m = copy.deepcopy(model)
        mean = m.step(H_COMM, end, vel, length, REEL_SPEED, WIND, RHO, substeps, mean_force=True)
        errors[substeps] = float(np.abs(mean - impulse / H_COMM).max())
        end_value = at(m, H_COMM)
        assert float(np.abs(end_value - impulse / H_COMM).max()) > 2.0  # of ~800 N
    assert errors[16] < 0.2 and errors[4] > 3.0 * errors[16], errors
    assert copy.deepcopy(model).step(H_COMM, end, vel, length, REEL_SPEED, WIND, RHO, 4) is None


def test_end_extrapolation_beats_zero_order_hold():
    """Moving the end along its velocity within a step is more accurate than holding it still."""
    # reference: the exact end motion, sampled 32 times finer (its end-position error, a h^2 / 2,
    # is 1000 times smaller and its end-velocity jumps, a h, 32 times)
    exact, _ = run_circle(1, h=H_COMM / 32)
    extrapolated, _ = run_circle(1)
    held, _ = run_circle(1, extrapolate=False)
    assert exact.shape == extrapolated.shape == held.shape
    err_extrapolated = float(np.abs(extrapolated.mean(axis=0) - exact.mean(axis=0)).max())
    err_held = float(np.abs(held.mean(axis=0) - exact.mean(axis=0)).max())
    assert err_held > 3.0 * err_extrapolated, (err_held, err_extrapolated)


@pytest.mark.parametrize("n_nodes", [10, 4, 23])
def test_published_shape_points_lie_on_the_chain(n_nodes):
    """The FMU's 10 shape points: the nodes themselves when N_t = 10, else points spaced evenly
    along the chain ground - nodes - aircraft (checked against np.interp on each axis)."""
    from fmus.tether.fmu import SHAPE_POINTS, Tether

    fmu = Tether(instance_name="t", resources=None)
    fmu.n_nodes = n_nodes
    fmu.aircraft_x, fmu.aircraft_y, fmu.aircraft_z = 150.0, 20.0, -120.0
    fmu.aircraft_vy, fmu.wind_x = 30.0, 12.0
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    for k in range(20):  # let the chain sag and swing out of the straight line
        fmu.do_step(0.01 * k, 0.01)
    end = np.array([fmu.aircraft_x, fmu.aircraft_y, fmu.aircraft_z]) + 0.01 * np.array(
        [fmu.aircraft_vx, fmu.aircraft_vy, fmu.aircraft_vz])
    chain = np.vstack([ZERO, fmu.model.pos, end])
    s = np.arange(1, SHAPE_POINTS + 1) * (n_nodes + 1) / (SHAPE_POINTS + 1)
    expected = np.column_stack([np.interp(s, np.arange(n_nodes + 2), chain[:, a])
                                for a in range(3)])
    points = np.array([[getattr(fmu, f"node_{i}_{a}") for a in "xyz"]
                       for i in range(1, SHAPE_POINTS + 1)])
    assert np.allclose(points, expected, rtol=0, atol=1e-9)
    if n_nodes == SHAPE_POINTS:
        assert np.array_equal(points, fmu.model.pos)


def test_the_rosenbrock_forcing_rate_is_the_time_derivative_of_the_node_forces():
    """dF/dt at fixed nodes on a sagging tether (the lumped catenary, every segment taut and
    turned from the next): reeling in (l_t_dot = -3 m/s) and moving the aircraft end
    (3 m/s) change the node forces as forcing_rate says, against central differences of
    segment_forces. Damping and drag off: the W-method's rate leaves their part out."""
    p = TetherParams(damping=0.0, drag_enabled=False)
    model = TetherModel(p)
    pos, vel = lumped_catenary(SPAN, HANG_LENGTH, p), np.zeros((p.n_nodes, 3))
    end, zero = np.array([SPAN, 0.0, 0.0]), np.zeros(3)

    def forces(end_at, length, rate, end_vel):
        return model.segment_forces(pos, vel, end_at, end_vel, length, rate, zero, RHO)

    for rate, end_vel in ((-3.0, zero), (0.0, np.array([1.0, 2.0, -2.0]))):
        _, _, _, tension, e, L = forces(end, HANG_LENGTH, rate, end_vel)
        assert np.all(L > HANG_LENGTH / (p.n_nodes + 1))  # taut
        K_end = model._jacobians(tension, e, L, HANG_LENGTH)[2]
        rate_of_f = model.forcing_rate(tension, e, L, HANG_LENGTH, rate, K_end, end_vel)
        d = 1e-6
        ahead = forces(end + d * end_vel, HANG_LENGTH + d * rate, rate, end_vel)[0]
        behind = forces(end - d * end_vel, HANG_LENGTH - d * rate, rate, end_vel)[0]
        numeric = ((ahead - behind) / (2 * d)).reshape(-1)
        scale = np.abs(numeric).max()
        assert scale > 10.0  # N/s: the nodes do feel it (it cancels on a straight tether)
        # what is left out: the rest length's change of the lumped weight, ~1e-2 N/s
        assert rate_of_f == pytest.approx(numeric, abs=1e-4 * scale)


def test_weight_and_drag_of_every_segment_reach_the_nodes_and_ends_once():
    """Force balance of the lumped model: the net forces on the nodes plus those on the aircraft
    and the winch add up to the tether's weight mu l_t g plus every segment's drag
    -1/2 rho C_D d L |v_n| v_n at its mid-point velocity (tensions cancel in pairs). The end
    moves across the wind, so the drag differs from segment to segment."""
    p = TetherParams()
    model = TetherModel(p)
    length, wind = 200.0, np.array([10.0, 0.0, 0.0])
    end, end_vel = np.array([150.0, 20.0, -135.0]), np.array([-3.0, 30.0, 4.0])
    model.straight(end * 1.002, end_vel)
    model.pos += np.array([0.0, 1.0, 0.0]) * np.sin(np.linspace(0.0, math.pi, p.n_nodes))[:, None]
    nodes, fa, fw, *_ = model.segment_forces(model.pos, model.vel, end, end_vel, length, 0.0,
                                             wind, RHO)
    P = np.vstack([ZERO, model.pos, end])
    V = np.vstack([ZERO, model.vel, end_vel])
    drag = np.zeros(3)
    for j in range(p.n_nodes + 1):
        d = P[j + 1] - P[j]
        e = d / np.linalg.norm(d)
        v = 0.5 * (V[j] + V[j + 1]) - wind
        v_n = v - (v @ e) * e
        drag -= 0.5 * RHO * p.drag_coefficient * p.diameter * np.linalg.norm(d) * \
            np.linalg.norm(v_n) * v_n
    weight = np.array([0.0, 0.0, p.mass_per_length * length * p.g])
    assert nodes.sum(axis=0) + fa + fw == pytest.approx(weight + drag, rel=1e-9, abs=1e-9)


def test_potential_energy_of_a_vertical_tether_is_its_weight_at_half_height():
    """energy() of an unstretched vertical tether at rest is mu l_t g H / 2 (centre of mass at
    half height), the half segment lumped into the aircraft end included."""
    p = TetherParams()
    model = TetherModel(p)
    length = 120.0
    end = np.array([0.0, 0.0, -length])
    model.straight(end, ZERO)
    assert model.energy(end, length) == pytest.approx(
        p.mass_per_length * length * p.g * length / 2.0, rel=1e-9)


def test_a_barely_slack_segment_pulled_straight_fast_carries_no_force():
    """Section 2.1: a segment transfers force only when taut. At 99.9 % of its rest length with
    its end moving away at 5 m/s the damper alone would pull with c_t,e 5 m/s = 1650 N (more
    than the spring's 133 N push): nothing is transmitted."""
    p = TetherParams(g=0.0, drag_enabled=False)
    model = TetherModel(p)
    length = 120.0
    e = np.array([0.6, 0.0, -0.8])
    end = 0.999 * length * e
    model.straight(end, ZERO)
    _, fa, fw, tension, _, _ = model.segment_forces(model.pos, model.vel, end, 5.0 * e, length,
                                                    0.0, ZERO, RHO)
    assert np.all(tension == 0.0) and np.all(fa == 0.0) and np.all(fw == 0.0)
    fa, fw = model.end_forces(end, 5.0 * e, length, 0.0, ZERO, RHO)
    assert np.all(fa == 0.0) and np.all(fw == 0.0)


def test_the_fmu_publishes_the_mean_force_over_the_step_when_asked() -> None:
    """average_force: the aircraft end pulled outwards at 5 m/s stretches the tether through
    the step, so the mean pull over it lies strictly between the pull at its start and at its
    end (what the FMU publishes without average_force)."""
    from fmus.tether.fmu import Tether

    pulls = {}
    for average in (False, True):
        fmu = Tether(instance_name="t", resources=None)
        fmu.average_force, fmu.substeps = average, 4
        end = np.array([fmu.aircraft_x, fmu.aircraft_y, fmu.aircraft_z])  # its start
        fmu.aircraft_vx, fmu.aircraft_vy, fmu.aircraft_vz = 5.0 * end / np.linalg.norm(end)
        fmu.enter_initialization_mode()
        fmu.exit_initialization_mode()
        start = fmu.aircraft_force
        fmu.do_step(0.0, 0.01)
        pulls[average] = fmu.aircraft_force
    assert start < pulls[True] < pulls[False], (start, pulls)
