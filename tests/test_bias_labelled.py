"""Estimation from already-associated plots (``estimate --associate-by``): mudeca.bias.labelled."""

from __future__ import annotations

import numpy as np
import pytest

from mudeca.bias.labelled import default_update_interval, estimate_labelled
from tests.synthetic import _err, _paths, _plots, _two

BIAS = [(0.0, 0.0, 0.0), (120.0, np.radians(0.4), np.radians(-0.2))]


@pytest.mark.parametrize("estimator", ["ls", "gls", "rls", "sliding", "ekf"])
def test_noise_free_labelled_plots_give_the_bias(estimator):
    sensors = _two()
    plots, labels = _plots(sensors, _paths(4), BIAS)
    res = estimate_labelled(plots, labels, sensors, estimator, update_interval=10.0,
                            window=500.0, forgetting=1e6, mode="joint", max_gap=None)
    e = _err(res.estimate, "B", BIAS[1])
    tol = 5.0 if estimator == "ekf" else 1e-3  # the ekf starts from a prior and filters
    assert abs(e[0]) < tol and np.all(np.abs(np.degrees(e[1:])) < tol / 100), (estimator, e)
    times = [h.time for h in res.history]
    assert len(times) >= 5 and np.all(np.diff(times) > 0)
    assert 0 < res.plots_used <= len(plots)


def test_default_batch_is_a_two_hundredth_of_the_data_at_least_a_second():
    assert default_update_interval(100.0) == 1.0
    assert default_update_interval(1000.0) == 5.0
    sensors = _two()
    plots, labels = _plots(sensors, _paths(2), BIAS)
    res = estimate_labelled(plots, labels, sensors, "gls")
    assert len(res.history) > 100  # 119 s of data in 1 s batches
