"""Distance to a reference trajectory: analytic cases for the split into radial and cross parts."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.summary import deviation_from_reference, distance_to_reference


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
