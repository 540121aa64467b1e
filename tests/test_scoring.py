"""Anomaly scoring (fdid.scoring): Mahalanobis distances against scipy, an injected outlier found,
the N-of-M debounce, alarm onsets and the choice of a threshold for a false-alarm rate."""

import math

import numpy as np
import pytest
from scipy.spatial import distance

from fdid.scoring import Mahalanobis, alarm_onsets, debounced, mahalanobis, select_threshold

WINDOWS_PER_HOUR = 36_000  # stride 10 at 100 Hz


def _correlated(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cov = np.array(
        [
            [1.0, 0.95, 0.0, 0.0],
            [0.95, 1.0, 0.0, 0.0],
            [0.0, 0.0, 4.0, 0.0],
            [0.0, 0.0, 0.0, 0.25],
        ]
    )
    return rng.multivariate_normal([1.0, -2.0, 0.0, 3.0], cov, size=n)


def test_score_equals_scipy_mahalanobis_per_row():
    model = Mahalanobis().fit(_correlated(2000, 0))
    x = _correlated(50, 1)
    s = model.score(x)
    assert s.shape == (50,)
    ref = [distance.mahalanobis(row, model.mean_, model.inv_cov_) for row in x]
    np.testing.assert_allclose(s, ref, rtol=1e-10)
    np.testing.assert_allclose(mahalanobis(x, model.mean_, model.inv_cov_), s)
    again = Mahalanobis.from_params(model.mean_, model.inv_cov_)
    np.testing.assert_allclose(again.score(x), s)


def test_fit_estimates_the_gaussian():
    e = _correlated(5000, 2)
    model = Mahalanobis().fit(e)
    np.testing.assert_allclose(model.mean_, e.mean(axis=0))
    np.testing.assert_allclose(model.cov_, np.cov(e, rowvar=False), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(model.inv_cov_ @ model.cov_, np.eye(4), atol=1e-9)
    # on normal data the squared distance averages the dimension (chi-square with 4 dof)
    assert np.mean(model.score(_correlated(5000, 3)) ** 2) == pytest.approx(4.0, rel=0.1)


def test_an_injected_outlier_scores_highest():
    model = Mahalanobis().fit(_correlated(2000, 4))
    x = _correlated(500, 5)
    # small in Euclidean terms, but against the 0.95 correlation of the first two dimensions
    x[137] = model.mean_ + np.array([1.2, -1.2, 0.0, 0.0])
    assert np.argmax(np.linalg.norm(x - model.mean_, axis=1)) != 137
    s = model.score(x)
    assert np.argmax(s) == 137
    assert s[137] > 1.5 * np.sort(s)[-2]


def test_fit_and_score_reject_bad_input():
    with pytest.raises(ValueError):
        Mahalanobis().fit(np.zeros((4, 4)))  # no more windows than dimensions
    with pytest.raises(ValueError):
        Mahalanobis().fit(np.zeros(100))
    bad = _correlated(100, 6)
    bad[3, 1] = np.nan
    with pytest.raises(ValueError):
        Mahalanobis().fit(bad)
    with pytest.raises(RuntimeError):
        Mahalanobis().score(_correlated(5, 7))
    model = Mahalanobis().fit(_correlated(100, 8))
    with pytest.raises(ValueError):
        model.score(bad)


def test_fit_survives_a_constant_dimension():
    e = _correlated(500, 9)
    e[:, 2] = 0.5
    model = Mahalanobis().fit(e)  # the ridge keeps the covariance invertible
    assert np.isfinite(model.score(e)).all()
    x = e[:10].copy()
    x[4, 2] = 1.5
    assert np.argmax(model.score(x)) == 4


def test_debounced_is_the_nth_largest_of_the_last_m():
    s = np.array([1.0, 5.0, 2.0, 7.0, 3.0, 0.0, 9.0])
    np.testing.assert_array_equal(debounced(s, 2, 3), [-np.inf, 1, 2, 5, 3, 3, 3])
    np.testing.assert_array_equal(debounced(s, 3, 3), [-np.inf, -np.inf, 1, 2, 2, 0, 0])
    np.testing.assert_array_equal(debounced(s, 1, 3), [1, 5, 5, 7, 7, 7, 9])
    np.testing.assert_array_equal(debounced(s, 1, 1), s)
    assert debounced(np.zeros(0), 2, 3).shape == (0,)


def test_debounced_above_threshold_means_n_of_the_last_m_above():
    rng = np.random.default_rng(10)
    s = rng.normal(size=300)
    for n, m in [(1, 1), (2, 3), (3, 5), (5, 5)]:
        d = debounced(s, n, m)
        for thr in (-0.5, 0.0, 1.0):
            above = s > thr
            brute = [above[max(0, i - m + 1) : i + 1].sum() >= n for i in range(len(s))]
            np.testing.assert_array_equal(d > thr, brute)


@pytest.mark.parametrize(("n", "m"), [(0, 3), (4, 3), (1, 0)])
def test_debounced_rejects_bad_n_of_m(n, m):
    with pytest.raises(ValueError):
        debounced(np.ones(5), n, m)


def test_alarm_onsets_are_rising_edges():
    d = np.array([0.0, 2.0, 2.0, 0.0, 3.0, 0.0, 0.0, 4.0, 4.0])
    np.testing.assert_array_equal(alarm_onsets(d, 1.0), [1, 4, 7])
    np.testing.assert_array_equal(alarm_onsets(d, 3.5), [7])
    np.testing.assert_array_equal(alarm_onsets(d, 2.0), [4, 7])  # strictly above
    np.testing.assert_array_equal(alarm_onsets(np.array([5.0, 5.0, 0.0]), 1.0), [0])
    assert len(alarm_onsets(d, 10.0)) == 0
    assert len(alarm_onsets(debounced(np.zeros(0), 2, 3), 0.0)) == 0
    # the debounce's -inf at the start never alarms
    assert len(alarm_onsets(debounced(np.zeros(5), 2, 3), -1.0)) == 1


def _normal_flights(n_flights: int, hours_each: float, seed: int) -> list[np.ndarray]:
    """Debounced (2 of 3) per-window scores of normal flights: i.i.d. exponential scores."""
    rng = np.random.default_rng(seed)
    n = round(hours_each * WINDOWS_PER_HOUR)
    return [debounced(rng.exponential(1.0, n), 2, 3) for _ in range(n_flights)]


def _alarms(flights: list[np.ndarray], thr: float) -> int:
    return int(sum(len(alarm_onsets(d, thr)) for d in flights))


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_select_threshold_meets_the_target_on_fresh_normal_flights(seed):
    hours_each, target = 0.1, 1.0
    fit = _normal_flights(60, hours_each, seed)  # 6 flight-hours
    hours = 60 * hours_each
    choice = select_threshold(fit, hours, target)
    allowed = math.floor(target * hours)
    assert choice.threshold == max(choice.empirical, choice.extrapolated)
    assert choice.normal_hours == hours and choice.target_per_hour == target
    # the empirical rule: at most target × hours alarms on the fitting flights
    assert _alarms(fit, choice.empirical) <= allowed
    assert choice.alarms_at_threshold == _alarms(fit, choice.threshold) <= allowed
    # a slightly lower threshold would break the empirical rule: it is the lowest one
    assert _alarms(fit, choice.empirical - 1e-9) > allowed
    # fresh flights, ten times as many hours: the rate holds (loosely: ≤ 3 × target)
    fresh = _normal_flights(600, hours_each, seed + 100)
    rate = _alarms(fresh, choice.threshold) / (600 * hours_each)
    assert rate <= 3 * target
    # and the threshold is not absurdly high: half of it alarms far more often than the target
    assert _alarms(fresh, choice.threshold / 2) / (600 * hours_each) > 10 * target


def test_select_threshold_extrapolates_when_the_target_is_below_what_was_observed():
    fit = _normal_flights(20, 0.1, 21)  # 2 h: a target of 0.1/h allows no alarm at all
    choice = select_threshold(fit, 2.0, 0.1)
    assert choice.alarms_at_threshold == 0
    assert choice.extrapolated > choice.empirical  # beyond the highest peak seen
    fresh = _normal_flights(400, 0.1, 22)  # 40 h
    assert _alarms(fresh, choice.threshold) <= 3 * 0.1 * 40


def test_select_threshold_rejects_bad_arguments():
    flights = _normal_flights(2, 0.01, 23)
    with pytest.raises(ValueError):
        select_threshold(flights, 0.0, 0.1)
    with pytest.raises(ValueError):
        select_threshold(flights, 1.0, 0.0)
    with pytest.raises(ValueError):
        select_threshold([], 1.0, 0.1)
    with pytest.raises(ValueError):
        select_threshold([np.full(3, -np.inf)], 1.0, 0.1)
