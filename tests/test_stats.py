import numpy as np
import pytest

from training.stats import (
    bootstrap_interval,
    episodes_to_convergence,
    percentile_interval,
    read_metrics,
    successful_return_curve,
    windowed,
)


def test_windowed_means_and_masks():
    values = np.arange(10.0)
    np.testing.assert_allclose(windowed(values, 5), [2.0, 7.0])
    mask = values >= 7
    out = windowed(values, 5, mask)
    assert np.isnan(out[0]) and out[1] == pytest.approx(8.0)


def test_successful_return_curve_ignores_failures():
    metrics = {"return": np.array([700.0, -900.0, 680.0, -50.0]),
               "success": np.array([1.0, 0.0, 1.0, 0.0])}
    np.testing.assert_allclose(successful_return_curve(metrics, window=2), [700.0, 680.0])


def test_convergence_is_where_the_curve_settles():
    curve = np.concatenate([np.linspace(0, 690, 20), np.full(30, 700.0)])
    # Window 19 (0-based) reaches 690, within 5 % of 700; all later ones stay.
    assert episodes_to_convergence(curve, window=10) == episodes_to_convergence(curve) // 10
    first = int(np.flatnonzero(np.abs(curve - 700) <= 35)[0])
    assert episodes_to_convergence(curve) == (first + 1) * 100
    dip = curve.copy()
    dip[40] = 300.0  # a late relapse moves convergence past it
    assert episodes_to_convergence(dip) == 42 * 100
    assert episodes_to_convergence(np.full(10, np.nan)) is None


@pytest.mark.parametrize("curve, expected", [
    # Settled from the start: the end of the first window.
    ([100.0] * 6, 100),
    # Exactly `tail` (5) finite windows give a final level; fewer give none.
    ([100.0] * 5, 100),
    ([100.0] * 3, None),
    # A window exactly 5 % off the final level (105 against 100) counts as inside.
    ([50.0, 105.0, 100.0, 100.0, 100.0, 100.0, 100.0], 200),
    # The final level is the mean of the last 5 windows, not 6: with 6 the 100s would be 16.7 % off.
    ([0.0, 100.0, 100.0, 100.0, 100.0, 100.0], 200),
    # A gap (NaN) before the last 5 windows is outside; the curve settles after it.
    ([100.0] * 5 + [np.nan] + [100.0] * 6, 700),
    # A curve whose last window is off its own final level never settles.
    ([100.0, 100.0, 100.0, 100.0, 200.0], None),
])
def test_convergence_of_hand_made_curves(curve, expected):
    assert episodes_to_convergence(np.array(curve)) == expected


def test_bootstrap_interval_brackets_the_mean():
    values = np.array([0.9, 0.95, 0.8, 1.0, 0.85, 0.9, 0.7, 0.95, 1.0, 0.92])
    mean, low, high = bootstrap_interval(values)
    assert mean == pytest.approx(values.mean())
    assert low < mean < high
    assert 0.0 <= low and high <= 1.0
    # The bootstrap SE of a mean of 10 is about sd / sqrt(10): a 95 % width of ~4 SE.
    se = values.std() / np.sqrt(values.size)
    assert high - low == pytest.approx(3.92 * se, rel=0.2)
    assert bootstrap_interval(np.array([0.4])) == (0.4, 0.4, 0.4)
    with pytest.raises(ValueError, match="values"):
        bootstrap_interval(np.array([]))


def test_bootstrap_interval_is_the_percentile_interval_of_its_seeded_resamples():
    """Against numpy directly: the resample means of default_rng(seed)'s index draws, and their
    quantiles at the requested confidence; another seed or confidence gives another interval."""
    values = np.array([0.9, 0.95, 0.8, 1.0, 0.85, 0.9, 0.7, 0.95, 1.0, 0.92])
    for seed, confidence in ((0, 0.95), (1, 0.95), (1, 0.5)):
        draws = np.random.default_rng(seed).integers(0, values.size, size=(2000, values.size))
        means = values[draws].mean(axis=1)
        alpha = (1 - confidence) / 2
        expected = (values.mean(), *np.quantile(means, [alpha, 1 - alpha]))
        got = bootstrap_interval(values, confidence=confidence, n_resamples=2000, seed=seed)
        assert got == pytest.approx(expected, abs=1e-12)
    assert bootstrap_interval(values, seed=1)[1:] != bootstrap_interval(values, seed=0)[1:]


def test_percentile_interval_runs_along_the_resamples_of_each_column():
    """(resamples, parts) estimates: each part's own interval, as np.quantile gives it per column."""
    rng = np.random.default_rng(4)
    estimates = np.stack([rng.normal(0, 1, 4000), rng.normal(10, 3, 4000)], axis=1)
    low, high = percentile_interval(estimates, 0.9)
    for column in range(2):
        np.testing.assert_allclose([low[column], high[column]],
                                   np.quantile(estimates[:, column], [0.05, 0.95]), rtol=1e-12)
    assert low[1] > high[0]  # the second part's interval lies well above the first's


def test_read_metrics_errors(tmp_path):
    with pytest.raises(ValueError, match="no file"):
        read_metrics(tmp_path / "missing.csv")
    path = tmp_path / "metrics.csv"
    path.write_text("episode,return,success\n")
    with pytest.raises(ValueError, match="no episodes"):
        read_metrics(path)
    path.write_text("episode,return,success\n0,12.5,1\n1,-3,0\n")
    m = read_metrics(path)
    np.testing.assert_allclose(m["return"], [12.5, -3.0])
