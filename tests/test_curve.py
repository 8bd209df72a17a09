"""Phase 2: the sigmoid fit of the degradation-performance curve."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from s3rr_gym import ConfigError, CurveConfig, S3RRError
from s3rr_gym.curve import SigmoidCurve, fit_sigmoid, sigmoid

ETA = np.linspace(0.0, 1.0, 21)
RAW = CurveConfig(normalize=False)
NORM = CurveConfig(normalize=True)

# (x0, y0, c, k): decreasing (k < 0, the usual shape) and increasing curves, inflection
# inside [0, 1].
PARAMS = [(0.5, 0.0, 1.0, -8.0), (0.3, 0.2, 0.7, -12.0), (0.65, -0.1, 1.2, -6.0), (0.5, 0.0, 1.0, 8.0)]


def _params(curve: SigmoidCurve):
    return np.array([curve.x0, curve.y0, curve.c, curve.k])


def test_sigmoid_formula():
    # sigma(x0) = c/2 + y0, and the limits are y0 (k < 0, eta -> inf) and y0 + c.
    assert sigmoid(0.3, 0.3, 0.2, 0.7, -12.0) == pytest.approx(0.2 + 0.35)
    assert sigmoid(1e3, 0.3, 0.2, 0.7, -12.0) == pytest.approx(0.2)
    assert sigmoid(-1e3, 0.3, 0.2, 0.7, -12.0) == pytest.approx(0.9)
    # overflow-safe: a huge exponent gives a finite value, no warning
    with np.errstate(over="raise"):
        assert np.isfinite(sigmoid(np.array([-1e6, 1e6]), 0.5, 0.0, 1.0, -1e4)).all()


@pytest.mark.parametrize("p", PARAMS)
def test_noiseless_recovery_raw_units(p):
    curve = fit_sigmoid(ETA, sigmoid(ETA, *p), RAW)
    np.testing.assert_allclose(_params(curve), p, rtol=1e-5, atol=1e-6)
    assert not curve.degenerate and curve.reason == ""
    assert not curve.fallback
    assert curve.r2 == pytest.approx(1.0, abs=1e-9)
    assert curve.rmse < 1e-6
    assert (curve.offset, curve.scale) == (0.0, 1.0)
    np.testing.assert_allclose(curve(ETA), sigmoid(ETA, *p), atol=1e-6)


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("noise_seed", range(4))
def test_noisy_recovery_raw_units(p, noise_seed):
    x0, y0, c, k = p
    sd = 0.02 * abs(c)
    y = sigmoid(ETA, *p) + np.random.default_rng(noise_seed).normal(0.0, sd, ETA.shape)
    curve = fit_sigmoid(ETA, y, RAW)
    assert not curve.degenerate
    assert curve.x0 == pytest.approx(x0, abs=0.05)
    assert curve.k == pytest.approx(k, rel=0.2)
    assert curve.c == pytest.approx(c, rel=0.1)
    assert curve.y0 == pytest.approx(y0, abs=0.1 * abs(c))
    # a least-squares fit with 4 parameters on 21 points leaves about the noise
    assert 0.4 * sd < curve.rmse < 1.5 * sd
    assert curve.r2 > 0.95


def _normalised_params(p, scale, shift):
    """Parameters of (scale * sigma_p(eta) + shift - lo) / (hi - lo) on ETA."""
    x0, y0, c, k = p
    raw = scale * sigmoid(ETA, *p) + shift
    lo, hi = raw.min(), raw.max()
    return np.array([x0, (scale * y0 + shift - lo) / (hi - lo), scale * c / (hi - lo), k]), lo, hi


@pytest.mark.parametrize("p", PARAMS)
def test_noiseless_recovery_normalised_units(p):
    # returns in the hundreds, as in MuJoCo: the fit happens in min-max normalised units
    scale, shift = 800.0, -250.0
    raw = scale * sigmoid(ETA, *p) + shift
    expected, lo, hi = _normalised_params(p, scale, shift)
    curve = fit_sigmoid(ETA, raw, NORM)
    assert curve.offset == pytest.approx(lo) and curve.scale == pytest.approx(hi - lo)
    np.testing.assert_allclose(_params(curve), expected, rtol=1e-4, atol=1e-5)
    assert not curve.degenerate
    # the curve lives in [0, 1] units; raw() maps back to returns
    assert curve(ETA).min() == pytest.approx(0.0, abs=1e-5)
    assert curve(ETA).max() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(curve.raw(ETA), raw, rtol=1e-6, atol=1e-4)
    # the fitted points are kept in raw units
    np.testing.assert_allclose(curve.means, raw)
    np.testing.assert_allclose(curve.levels, ETA)


@pytest.mark.parametrize("noise_seed", range(4))
def test_noisy_recovery_normalised_units(noise_seed):
    p = (0.4, 100.0, 500.0, -10.0)
    raw = sigmoid(ETA, *p) + np.random.default_rng(noise_seed).normal(0.0, 10.0, ETA.shape)
    curve = fit_sigmoid(ETA, raw, NORM)
    lo, hi = raw.min(), raw.max()
    assert not curve.degenerate
    assert curve.x0 == pytest.approx(0.4, abs=0.05)
    assert curve.k == pytest.approx(-10.0, rel=0.2)
    assert curve.c == pytest.approx(500.0 / (hi - lo), rel=0.1)
    assert curve.y0 == pytest.approx((100.0 - lo) / (hi - lo), abs=0.1)
    np.testing.assert_allclose(curve.raw(ETA), sigmoid(ETA, *p), atol=3 * 10.0)


def test_normalisation_is_what_makes_large_returns_fittable():
    # SSRR normalises because the fixed initial guess (.., .., 1, -1) is in [0, 1]
    # units: the same large-scale data fitted raw is degenerate, normalised it is not.
    p = (0.4, 100.0, 500.0, -10.0)
    raw = sigmoid(ETA, *p)
    assert not fit_sigmoid(ETA, raw, NORM).degenerate
    assert fit_sigmoid(ETA, raw, RAW).degenerate


def test_unsorted_levels_give_the_same_fit():
    p = PARAMS[1]
    perm = np.random.default_rng(0).permutation(len(ETA))
    a = fit_sigmoid(ETA, sigmoid(ETA, *p), RAW)
    b = fit_sigmoid(ETA[perm], sigmoid(ETA[perm], *p), RAW)
    np.testing.assert_allclose(_params(a), _params(b), rtol=1e-6, atol=1e-8)
    assert b.levels == tuple(sorted(b.levels))


@pytest.mark.parametrize("x0", [1.6, -0.5, 1.4])
@pytest.mark.parametrize("config", [RAW, NORM], ids=["raw", "normalised"])
def test_degenerate_inflection_outside_unit_interval(x0, config):
    # data from a sigmoid whose inflection lies outside [0, 1]: on [0, 1] it is only a
    # tail, and the fit must say so rather than pretend to be a sigmoid on [0, 1]
    curve = fit_sigmoid(ETA, sigmoid(ETA, x0, 0.0, 1.0, -5.0 if x0 != 1.4 else -8.0), config)
    assert curve.degenerate
    assert not (0.0 <= curve.x0 <= 1.0)
    assert "outside [0, 1]" in curve.reason and "inflection" in curve.reason


def test_inflection_on_the_border_is_not_degenerate():
    curve = fit_sigmoid(ETA, sigmoid(ETA, 0.95, 0.0, 1.0, -10.0), RAW)
    assert curve.x0 == pytest.approx(0.95, abs=1e-4)
    assert not curve.degenerate


@pytest.mark.parametrize("config", [RAW, NORM], ids=["raw", "normalised"])
def test_degenerate_constant_means(config):
    curve = fit_sigmoid(ETA, np.full(ETA.shape, -42.0), config)
    assert curve.degenerate and curve.fallback
    assert "same mean" in curve.reason
    # falls back to the (constant) data, in fitted units, and raw() gives the returns back
    np.testing.assert_allclose(curve.raw(np.array([0.0, 0.37, 1.0])), -42.0)
    assert np.ptp(curve(np.linspace(0, 1, 7))) == 0.0


@pytest.mark.parametrize("n", [2, 3])
def test_degenerate_too_few_levels_interpolates(n):
    levels = np.linspace(0.0, 1.0, n)
    means = np.array([300.0, 120.0, -50.0][:n])
    curve = fit_sigmoid(levels, means, NORM)
    assert curve.degenerate and curve.fallback
    assert f"{n} levels" in curve.reason
    # linear interpolation of the points (a sigmoid has 4 parameters)
    np.testing.assert_allclose(curve.raw(levels), means)
    mid = 0.5 * (levels[0] + levels[1])
    assert curve.raw(mid) == pytest.approx(0.5 * (means[0] + means[1]))
    assert 0.0 <= float(curve(mid)) <= 1.0


def test_four_levels_are_enough():
    levels = np.array([0.0, 0.3, 0.6, 1.0])
    curve = fit_sigmoid(levels, sigmoid(levels, 0.5, 0.0, 1.0, -6.0), RAW)
    assert not curve.fallback and not curve.degenerate
    assert curve.x0 == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize(
    "levels, means, match",
    [
        ([0.0, 0.5, 1.0], [1.0, 2.0], "matching 1-d"),
        ([0.5], [1.0], "at least 2 points"),
        ([], [], "at least 2 points"),
        ([[0.0, 1.0], [0.5, 0.2]], [[1.0, 2.0], [3.0, 4.0]], "1-d"),
        ([0.0, 0.5, 1.0, 0.7], [1.0, np.nan, 0.0, 0.3], "finite"),
        ([0.0, 0.5, 1.0, 0.7], [1.0, np.inf, 0.0, 0.3], "finite"),
        ([0.0, np.nan, 1.0, 0.7], [1.0, 0.5, 0.0, 0.3], "finite"),
    ],
)
def test_bad_input_raises(levels, means, match):
    with pytest.raises(ConfigError, match=match) as info:
        fit_sigmoid(levels, means)
    assert isinstance(info.value, S3RRError) and isinstance(info.value, ValueError)


def test_dict_round_trip_and_frozen():
    curve = fit_sigmoid(ETA, 50.0 * sigmoid(ETA, *PARAMS[0]), NORM)
    again = SigmoidCurve.from_dict(curve.to_dict())
    assert again == curve
    np.testing.assert_array_equal(again(ETA), curve(ETA))
    with pytest.raises(dataclasses.FrozenInstanceError):
        curve.x0 = 0.1  # type: ignore[misc]
