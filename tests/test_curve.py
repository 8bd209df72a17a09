"""Phase 2: the degradation-performance curve.

The first half tests the [SSRR] paper's free sigmoid fit (``method="sigmoid_unconstrained"``,
as it always was); the second half the default constrained fit, its monotone fallbacks
and the reasons it records."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from s3rr_gym import ConfigError, CurveConfig, S3RRError
from s3rr_gym.phase2.curve import SigmoidCurve, fit_curve, fit_sigmoid, level_spearman, sigmoid

ETA = np.linspace(0.0, 1.0, 21)
# the paper's free fit (these tests' assertions predate the constrained default)
RAW = CurveConfig(normalize=False, method="sigmoid_unconstrained")
NORM = CurveConfig(normalize=True, method="sigmoid_unconstrained")
# the default: constrained to be non-increasing with x0 in [0, 1], monotone fallback
CON_RAW = CurveConfig(normalize=False)
CON = CurveConfig()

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


@pytest.mark.parametrize("config", [RAW, NORM, CON_RAW, CON], ids=["raw", "normalised", "con-raw", "con"])
def test_degenerate_constant_means(config):
    curve = fit_sigmoid(ETA, np.full(ETA.shape, -42.0), config)
    assert curve.degenerate and curve.fallback
    assert "same mean" in curve.reason
    # falls back to the (constant) data, in fitted units, and raw() gives the returns back
    np.testing.assert_allclose(curve.raw(np.array([0.0, 0.37, 1.0])), -42.0)
    assert np.ptp(curve(np.linspace(0, 1, 7))) == 0.0


@pytest.mark.parametrize("config", [NORM, CON], ids=["free", "constrained"])
@pytest.mark.parametrize("n", [2, 3])
def test_degenerate_too_few_levels_interpolates(n, config):
    levels = np.linspace(0.0, 1.0, n)
    means = np.array([300.0, 120.0, -50.0][:n])
    curve = fit_sigmoid(levels, means, config)
    assert curve.degenerate and curve.fallback
    assert f"{n} levels" in curve.reason
    # linear interpolation of the points (a sigmoid has 4 parameters)
    np.testing.assert_allclose(curve.raw(levels), means)
    mid = 0.5 * (levels[0] + levels[1])
    assert curve.raw(mid) == pytest.approx(0.5 * (means[0] + means[1]))
    assert 0.0 <= float(curve(mid)) <= 1.0


@pytest.mark.parametrize("config", [RAW, CON_RAW], ids=["free", "constrained"])
def test_four_levels_are_enough(config):
    levels = np.array([0.0, 0.3, 0.6, 1.0])
    curve = fit_sigmoid(levels, sigmoid(levels, 0.5, 0.0, 1.0, -6.0), config)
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


@pytest.mark.parametrize("config", [NORM, CON], ids=["free", "constrained"])
def test_dict_round_trip_and_frozen(config):
    curve = fit_sigmoid(ETA, 50.0 * sigmoid(ETA, *PARAMS[0]), config)
    again = SigmoidCurve.from_dict(curve.to_dict())
    assert again == curve
    np.testing.assert_array_equal(again(ETA), curve(ETA))
    with pytest.raises(dataclasses.FrozenInstanceError):
        curve.x0 = 0.1  # type: ignore[misc]


# --- the default: constrained sigmoid, monotone fallbacks, reasons ---------------------------

DECREASING = PARAMS[:3]


def _strictly_decreasing(curve, levels=ETA):
    return bool(np.all(np.diff(curve(np.asarray(levels))) < 0))


def _in_bounds(curve):
    return 0.0 <= curve.x0 <= 1.0 and curve.c >= 0.0 and curve.k <= 0.0


@pytest.mark.parametrize("p", DECREASING + [(0.95, 0.0, 1.0, -10.0), (0.0, 0.1, 0.8, -4.0)])
def test_constrained_recovers_clean_parameters(p):
    curve = fit_curve(ETA, sigmoid(ETA, *p), CON_RAW)
    assert curve.method == "sigmoid" and not curve.degenerate and not curve.fallback
    assert curve.reason == "" and curve.monotone and curve.spearman == pytest.approx(-1.0)
    np.testing.assert_allclose(_params(curve), p, rtol=1e-4, atol=1e-5)
    assert curve.r2 == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("p", DECREASING)
def test_constrained_recovers_clean_parameters_normalised(p):
    scale, shift = 800.0, -250.0
    expected, _, _ = _normalised_params(p, scale, shift)
    curve = fit_curve(ETA, scale * sigmoid(ETA, *p) + shift, CON)
    assert curve.method == "sigmoid"
    np.testing.assert_allclose(_params(curve), expected, rtol=1e-4, atol=1e-5)


def test_constrained_fit_needs_no_normalisation():
    # the free fit fails on raw returns in the hundreds (fixed initial guess); the
    # constrained one solves (y0, c) exactly on a grid of (x0, k) and does not
    p = (0.4, 100.0, 500.0, -10.0)
    assert fit_sigmoid(ETA, sigmoid(ETA, *p), RAW).degenerate
    curve = fit_curve(ETA, sigmoid(ETA, *p), CON_RAW)
    assert curve.method == "sigmoid"
    np.testing.assert_allclose(_params(curve), p, rtol=1e-4)


@pytest.mark.parametrize(
    "levels, truth, sd, free_loses",
    [
        (ETA, lambda e: sigmoid(e, 0.4, 0.0, 1.0, -6.0), 0.15, 0),
        (ETA, lambda e: 1.0 - e, 0.4, 3),  # noise of 40 % of the range
        (np.linspace(0.0, 1.0, 5), lambda e: sigmoid(e, 0.5, 0.0, 1.0, -5.0), 0.15, 3),
    ],
    ids=["sigmoid-21", "linear-21-very-noisy", "sigmoid-5"],
)
def test_constrained_keeps_the_eta_ordering_on_noisy_monotone_data(levels, truth, sd, free_loses):
    # 40 noise draws: every constrained curve strictly decreases over the levels, so no
    # two levels share a target; on the noisier cases the free fit on the same draws
    # loses the ordering (6 and 6 of 40 when written)
    free_lost = 0
    for seed in range(40):
        means = 500.0 * (truth(levels) + np.random.default_rng(seed).normal(0.0, sd, levels.shape)) - 900.0
        curve = fit_curve(levels, means, CON)
        assert curve.method in ("sigmoid", "isotonic", "linear"), (seed, curve.reason)
        assert _strictly_decreasing(curve, levels), (seed, curve.method, curve.reason)
        assert bool(curve.reason) == curve.degenerate == curve.fallback
        if curve.method == "sigmoid":
            assert _in_bounds(curve) and curve.r2 >= CON.min_r2
        free_lost += not _strictly_decreasing(fit_sigmoid(levels, means, NORM), levels)
    assert free_lost >= free_loses


def test_non_monotone_data_is_flagged_and_the_fallback_is_non_increasing():
    means = np.array([5.0, 9.0, 1.0, 6.0, 0.0, 7.0, -2.0, 4.0])
    levels = np.linspace(0.0, 1.0, len(means))
    curve = fit_curve(levels, means, CON)
    rho = level_spearman(levels, means)
    assert curve.spearman == pytest.approx(rho) and rho > CON.max_spearman
    assert not curve.monotone and curve.degenerate and curve.fallback
    assert curve.method == "isotonic"
    assert "not monotone" in curve.reason and f"{rho:.2f}" in curve.reason
    assert _strictly_decreasing(curve, levels)
    # the knots are the pooled blocks of the non-increasing isotonic fit, in fitted units
    y = (means - curve.offset) / curve.scale
    kx, ky = np.array(curve.knot_levels), np.array(curve.knot_values)
    assert np.all(np.diff(kx) > 0) and np.all(np.diff(ky) < 0) and 2 <= len(kx) < len(levels)
    # the blocks' values are means of consecutive points: the first block is {5, 9}
    assert ky[0] == pytest.approx((y[0] + y[1]) / 2) and kx[0] == pytest.approx((levels[0] + levels[1]) / 2)
    assert 0.0 < curve.r2 < 1.0


def test_means_rising_with_eta_give_a_linear_curve_that_says_so():
    # g ranks the levels backwards: no decreasing trend is left (one isotonic block),
    # so the targets follow the degrader's ordering alone, over the data's range
    levels = np.array([0.0, 0.44, 0.78, 1.0])
    means = np.array([-6596.0, -7017.6, -6520.1, -5800.9])  # demo_reduction, quick profile
    curve = fit_curve(levels, means, CON)
    assert curve.method == "linear" and curve.degenerate and not curve.monotone
    assert "no decreasing trend" in curve.reason and "not monotone" in curve.reason
    np.testing.assert_allclose(curve.raw(levels[[0, -1]]), [means.max(), means.min()])
    assert _strictly_decreasing(curve, levels)


def test_measured_weight_sparsity_case_keeps_its_order():
    # level means of weight_sparsity at 303k AIRL steps (benchmarks/results/quick_airl300k):
    # the free fit is degenerate and flat, so every level got the same target
    levels = np.linspace(0.0, 1.0, 5)
    means = np.array([-7778.4, -8493.6, -7415.6, -8115.2, -8829.7])
    free = fit_sigmoid(levels, means, NORM)
    assert free.degenerate and np.ptp(free(levels)) < 1e-3
    curve = fit_curve(levels, means, CON)
    assert _strictly_decreasing(curve, levels) and np.ptp(curve(levels)) > 0.5
    assert curve.spearman == pytest.approx(-0.5)


def test_poor_fit_falls_back_with_its_r2():
    y = 1.0 - ETA + np.random.default_rng(3).normal(0.0, 0.2, ETA.shape)
    strict = CurveConfig(min_r2=0.999)
    curve = fit_curve(ETA, y, strict)
    assert curve.method == "isotonic" and "fits poorly" in curve.reason and "< 0.999" in curve.reason
    assert _strictly_decreasing(curve)
    assert fit_curve(ETA, y, CON).method == "sigmoid"


def test_step_data_do_not_collapse_levels():
    # a near-step (|k| at its bound) gives whole groups of levels the same target: refused
    y = np.where(ETA < 0.5, 1.0, 0.0) + np.random.default_rng(0).normal(0.0, 0.02, ETA.shape)
    curve = fit_curve(ETA, y, CON)
    assert curve.method == "isotonic" and "same target" in curve.reason
    assert _strictly_decreasing(curve)


@pytest.mark.parametrize("config", [CON_RAW, CON], ids=["raw", "normalised"])
def test_flat_data_give_a_flat_curve_and_say_so(config):
    curve = fit_curve(ETA, np.full(ETA.shape, 17.5), config)
    assert curve.method == "flat" and curve.degenerate and "flat" in curve.reason
    assert np.ptp(curve(ETA)) == 0.0
    np.testing.assert_allclose(curve.raw(ETA), 17.5)
    assert np.isnan(curve.spearman) and not curve.monotone
    assert SigmoidCurve.from_dict(curve.to_dict()) == curve  # NaN fields round-trip


def test_forced_isotonic_method():
    y = sigmoid(ETA, 0.5, 0.0, 1.0, -8.0)
    curve = fit_curve(ETA, y, CurveConfig(method="isotonic"))
    assert curve.method == "isotonic" and not curve.degenerate and curve.reason == ""
    np.testing.assert_allclose(curve.raw(ETA), y, atol=1e-12)  # monotone data: through every point


def test_curve_methods_round_trip_through_json():
    import json

    rng = np.random.default_rng(0)
    for means in (sigmoid(ETA, 0.5, 0.0, 1.0, -8.0), rng.normal(size=ETA.shape), ETA.copy()):
        curve = fit_curve(ETA, means, CON)
        again = SigmoidCurve.from_dict(json.loads(json.dumps(curve.to_dict())))
        assert again == curve and again.method == curve.method
        np.testing.assert_array_equal(again(ETA), curve(ETA))


def test_dicts_written_before_method_still_load():
    old = {"x0": 0.5, "y0": 0.0, "c": 1.0, "k": -1.0, "levels": [0.0, 1.0], "means": [2.0, 0.0],
           "offset": 0.0, "scale": 2.0, "degenerate": True, "reason": "2 levels", "rmse": 0.0,
           "r2": float("nan"), "fallback": True}
    curve = SigmoidCurve.from_dict(old)
    assert curve.method == "interpolation"
    np.testing.assert_allclose(curve.raw([0.0, 0.5, 1.0]), [2.0, 1.0, 0.0])
    free = SigmoidCurve.from_dict({**old, "fallback": False, "degenerate": False, "k": -8.0})
    assert free.method == "sigmoid_unconstrained"
    np.testing.assert_allclose(free(0.5), 0.5)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"method": "spline"}, "'sigmoid', 'sigmoid_unconstrained', 'isotonic'"),
        ({"min_r2": 1.5}, "min_r2"),
        ({"min_r2": float("nan")}, "min_r2"),
        ({"max_spearman": -1.5}, "max_spearman"),
        ({"max_spearman": True}, "max_spearman"),
        ({"min_gap": -0.1}, "min_gap"),
        ({"max_steepness": 0.0}, "max_steepness"),
        ({"max_steepness": float("inf")}, "max_steepness"),
    ],
)
def test_curve_config_validation(kwargs, match):
    with pytest.raises(ConfigError, match=match) as info:
        CurveConfig(**kwargs)
    assert isinstance(info.value, ValueError) and repr(next(iter(kwargs.values()))) in str(info.value)


def test_an_isotonic_fit_that_keeps_little_of_the_range_becomes_linear():
    # the noise_noisy_airl cell of the quick profile: g's level means rise with eta
    # (rho = +0.30) and the isotonic fit keeps 3 % of their range: near-flat targets,
    # so the targets follow eta instead; a looser min_range keeps the isotonic curve
    means = np.array([-5502.0, -5612.3, -5042.7, -5204.6, -5018.3, -5381.4, -4434.1, -5299.6, -5265.7,
                      -5233.2, -4836.7, -5347.0, -5273.6, -4468.7, -4806.6, -5553.0, -4978.1, -5594.1,
                      -4804.2, -4809.9])
    levels = np.round(0.05 * np.arange(20), 2)
    curve = fit_curve(levels, means, CON)
    assert curve.method == "linear" and "keeps 0.03 of the range" in curve.reason
    loose = fit_curve(levels, means, CurveConfig(min_range=0.01))
    assert loose.method == "isotonic" and np.ptp(loose(levels)) < 0.1
    assert _strictly_decreasing(curve, levels) and _strictly_decreasing(loose, levels)
