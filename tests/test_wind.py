"""Wind field of section 4.2 (fmus/wind/model.py): mean wind V along X plus a uniformly
distributed perturbation of +-a V on each axis (a = 0.1 in the paper)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.wind.model import WindField

V, A = 12.0, 0.1
T_LONG = 2000.0  # s: 2000 knots at the default 1 s gust interval
DT = 0.05  # s: 20 samples per knot interval


def sample(field, times):
    return np.array([field.at(float(t)) for t in times])


@pytest.fixture(scope="module")
def long_record():
    """(times, wind) over 2000 s for three seeds."""
    times = np.arange(0.0, T_LONG, DT)
    return times, {seed: sample(WindField(V, A, seed), times) for seed in (1, 2, 3)}


def test_same_seed_same_wind():
    """Two fields built with the same seed blow the same wind."""
    times = np.linspace(0.0, 300.0, 1001)
    np.testing.assert_array_equal(sample(WindField(V, A, 7), times),
                                  sample(WindField(V, A, 7), times))


def test_different_seeds_differ():
    """Different seeds give different perturbations (on practically every sample and axis)."""
    times = np.linspace(0.0, 300.0, 1001)
    a, b = sample(WindField(V, A, 7), times), sample(WindField(V, A, 8), times)
    assert np.mean(a != b) > 0.99


def test_independent_of_query_order_and_spacing():
    """The wind at a time is the same whatever times were asked before, and in which order."""
    rng = np.random.default_rng(0)
    times = np.concatenate([rng.uniform(0.0, 9000.0, 200), [0.0, 1.0, 4095.0, 4096.0, 4097.5]])
    reference = sample(WindField(V, A, 11), times)
    # asked in a shuffled order
    order = rng.permutation(len(times))
    shuffled = sample(WindField(V, A, 11), times[order])
    np.testing.assert_array_equal(shuffled, reference[order])
    # after a fine walk (10 ms steps over 200 s) and a jump far ahead (past the first knot block)
    walked = WindField(V, A, 11)
    sample(walked, np.arange(0.0, 200.0, 0.01))
    walked.at(20000.0)
    np.testing.assert_array_equal(sample(walked, times), reference)
    # after coarse, irregular steps
    coarse = WindField(V, A, 11)
    sample(coarse, np.cumsum(rng.uniform(0.1, 7.0, 500)))
    np.testing.assert_array_equal(sample(coarse, times), reference)


def test_wind_is_continuous_in_time():
    """The perturbation has no jumps: across knots it changes by at most 2 a V per gust interval."""
    field = WindField(V, A, 5)
    eps = 1e-6
    for knot in (1.0, 2.0, 17.0, 4096.0):
        before, after = np.array(field.at(knot - eps)), np.array(field.at(knot + eps))
        assert np.abs(after - before).max() <= 2 * A * V * 2 * eps / 1.0 + 1e-12


def test_components_within_bounds(long_record):
    """X stays in [V(1-a), V(1+a)], Y and Z in [-aV, aV], and the bounds are nearly reached."""
    _, records = long_record
    for wind in records.values():
        assert wind[:, 0].min() >= V * (1 - A) and wind[:, 0].max() <= V * (1 + A)
        assert np.abs(wind[:, 1:]).max() <= A * V
        # 2000 uniform knots per axis: P(all within 0.95 aV) = 0.95^2000 ~ 1e-45, so an amplitude
        # scaled too small would fail here
        deviation = np.abs(wind - [V, 0.0, 0.0]).max(axis=0)
        assert np.all(deviation > 0.95 * A * V)


def test_long_record_means(long_record):
    """Over 2000 s each perturbation averages to ~0 and the mean X wind is V."""
    _, records = long_record
    # The time mean over n knot intervals is aV times the trapezoidal mean of n + 1 independent
    # knots uniform in [-1, 1] (variance 1/3): standard error aV / sqrt(3 n) = 0.0155 m/s for
    # n = 2000. Four standard errors: a false alarm has probability 6e-5 per axis.
    tolerance = 4.0 * A * V / math.sqrt(3.0 * T_LONG)
    for wind in records.values():
        mean = wind.mean(axis=0)
        assert abs(mean[0] - V) < tolerance
        assert abs(mean[1]) < tolerance and abs(mean[2]) < tolerance


def test_long_record_variance(long_record):
    """The perturbation's variance is 2 (aV)^2 / 9: knots of variance (aV)^2/3, joined linearly."""
    # between independent knots k0, k1 the value (1 - f) k0 + f k1 has mean square
    # (aV)^2 / 3 * ((1 - f)^2 + f^2), whose average over f is 2/3
    _, records = long_record
    expected = 2.0 * (A * V) ** 2 / 9.0
    for wind in records.values():
        variance = (wind - [V, 0.0, 0.0]).var(axis=0)
        # relative standard error ~ sqrt(0.8 / 2000) = 2 % for a uniform variable; allow 10 %
        np.testing.assert_allclose(variance, expected, rtol=0.10)


def test_zero_turbulence_is_the_mean_wind():
    """With no turbulence the wind is exactly (V, 0, 0) at every time."""
    field = WindField(V, 0.0, 3)
    for t in np.linspace(0.0, 5000.0, 777):
        assert field.at(float(t)) == (V, 0.0, 0.0)


def test_axes_are_independent(long_record):
    """The three perturbation components are uncorrelated (independent knot sequences)."""
    _, records = long_record
    for wind in records.values():
        c = np.corrcoef((wind - [V, 0.0, 0.0]).T)
        # correlation of 2000 independent knot pairs: standard error 1/sqrt(2000) = 0.022
        assert np.abs(c[np.triu_indices(3, 1)]).max() < 4.0 / math.sqrt(T_LONG)


def test_knots_are_one_gust_interval_apart():
    """The k-th knot is the k-th draw at t = k * gust_interval whatever the interval, and the
    wind is linear between knots (mid-interval value = mean of the two knots)."""
    fine, coarse = WindField(V, A, 5, gust_interval=1.0), WindField(V, A, 5, gust_interval=2.5)
    for k in range(30):
        assert coarse.perturbation(2.5 * k) == pytest.approx(fine.perturbation(float(k)),
                                                              abs=1e-12)
        mid = coarse.perturbation(2.5 * k + 1.25)
        ends = 0.5 * (coarse.perturbation(2.5 * k) + coarse.perturbation(2.5 * (k + 1)))
        assert mid == pytest.approx(ends, abs=1e-12)


def test_the_fmu_outputs_the_wind_at_the_end_of_each_step() -> None:
    """Through the FMU class, steps of 0.3 s and 0.7 s from t0 = 2 s: after each doStep the
    outputs are the field at the step's end time (not its start, one step stale)."""
    from fmus.wind.fmu import Wind

    fmu = Wind(instance_name="w", resources=None)
    fmu.seed = 3
    fmu.setup_experiment(2.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    field = WindField(12.0, 0.1, 3)
    assert (fmu.wind_x, fmu.wind_y, fmu.wind_z) == tuple(field.at(2.0))
    t = 2.0
    for h in (0.3, 0.7):
        fmu.do_step(t, h)
        t += h
        assert (fmu.wind_x, fmu.wind_y, fmu.wind_z) == tuple(field.at(t))


@pytest.mark.parametrize(("turbulence", "accepted"), [(1.0, True), (1.0 + 1e-12, False)])
def test_the_fmu_accepts_a_parameter_at_its_maximum(turbulence: float, accepted: bool) -> None:
    """FMI 2.0 (2.2.7) bounds are inclusive: turbulence = 1 (its max) is valid, just above is
    refused when initialization is entered."""
    from fmus.wind.fmu import Wind

    fmu = Wind(instance_name="w", resources=None)
    fmu.turbulence = turbulence
    if accepted:
        fmu.enter_initialization_mode()
    else:
        with pytest.raises(ValueError, match="turbulence = 1: must be at most 1"):
            fmu.enter_initialization_mode()
