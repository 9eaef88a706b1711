"""Brier score, reliability table and the calibrated fit on known toy cases."""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.services.selection import (SelectionError, TrainConfig, brier_score, cross_validate, reliability,
                                           score, train)


def test_brier_on_a_known_case() -> None:
    assert brier_score([1.0, 0.0, 0.5, 0.8], [1, 0, 1, 0]) == pytest.approx((0 + 0 + 0.25 + 0.64) / 4)
    assert brier_score(np.full(10, 0.5), np.arange(10) % 2) == pytest.approx(0.25)
    with pytest.raises(SelectionError, match="lie in"):
        brier_score([1.2], [1])


def test_reliability_on_a_known_case() -> None:
    p = np.array([0.05, 0.15, 0.15, 0.55, 0.95, 1.0])
    y = np.array([0, 0, 1, 1, 1, 1])
    rel = reliability(p, y, bins=10)
    assert rel.count.tolist() == [1, 2, 0, 0, 0, 1, 0, 0, 0, 2]  # 1.0 falls in the last bin
    assert rel.observed[1] == pytest.approx(0.5) and rel.mean_predicted[1] == pytest.approx(0.15)
    assert np.isnan(rel.observed[2]) and rel.mean_predicted[9] == pytest.approx(0.975)
    expected = (1 * 0.05 + 2 * 0.35 + 1 * 0.45 + 2 * 0.025) / 6
    assert rel.ece == pytest.approx(expected)


def test_calibrated_fit_matches_frequencies_on_a_shifted_toy() -> None:
    """Labels drawn with P(good) = sigmoid(3 x - 1): a calibrated fit's predictions track the frequencies."""
    rng = np.random.default_rng(7)
    X = rng.normal(size=(3000, 2))
    y = (rng.uniform(size=3000) < 1 / (1 + np.exp(-(3 * X[:, 0] - 1)))).astype(int)
    cv = cross_validate(X, y, folds=5, seed=0, config=TrainConfig(calibrate=True))
    rel = reliability(cv.oof_p_good, y, bins=5)
    assert rel.ece < 0.05 and cv.brier < 0.2


def test_platt_is_folded_into_the_weights() -> None:
    from stairgrasp.services.selection import FEATURE_NAMES

    rng = np.random.default_rng(3)
    X = rng.normal(size=(400, 19))
    y = (rng.uniform(size=400) < 1 / (1 + np.exp(-2 * X[:, 0]))).astype(int)
    m = train(X, y, feature_names=FEATURE_NAMES, config=TrainConfig(calibrate=True))
    assert m.calibration is not None and m.calibration["C"] in TrainConfig().Cs
    z = ((X - m.mean) / m.scale) @ m.coef + m.intercept
    np.testing.assert_allclose(score(m, X), 1 / (1 + np.exp(-z)), rtol=1e-9)
    plain = train(X, y, feature_names=FEATURE_NAMES)
    assert plain.calibration is None
