"""The typed run metrics: convergence per component and sensor, and the metrics.json form."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from mudeca.scenarios.evaluation.metrics import convergence
from mudeca.scenarios.evaluation.run_metrics import rounded


def _frames():
    t = np.arange(1.0, 11.0)
    # range settles from t = 4, azimuth from t = 7; elevation never (last update outside)
    err = pd.DataFrame({"time": t, "sensor": "A",
                        "range": np.where(t < 4, 5.0, 0.5),
                        "azimuth": np.where(t < 7, 5.0, 1.5),
                        "elevation": np.where(t == 10, 9.0, 0.1)})
    two_d = err.assign(sensor="B", elevation=np.nan)
    bound = pd.DataFrame({"time": [0.0], "sensor": ["A"], "range": [1.0], "azimuth": [1.0],
                          "elevation": [1.0]})
    bound_b = bound.assign(sensor="B", elevation=np.nan)
    return pd.concat([err, two_d]), pd.concat([bound, bound_b])


def test_convergence_per_component_and_sensor():
    errors, bound = _frames()
    c = convergence(errors, bound, k=2.0, t0=1.0)
    a, b = c["A"], c["B"]
    assert a.component_time_s == {"range": 3.0, "azimuth": 6.0, "elevation": None}
    assert a.time_s is None and a.max_ratio_after is None
    # a 2-D sensor has no elevation; it converges when its azimuth does
    assert b.component_time_s == {"range": 3.0, "azimuth": 6.0}
    assert b.time_s == 6.0 and b.max_ratio_after == pytest.approx(1.5)


def test_rounded_to_six_significant_digits():
    doc = rounded({"a": 0.7250000000000001, "b": [np.float64(1 / 3), np.int64(7)],
                   "c": float("nan"), "d": None, "e": True})
    assert json.dumps(doc) == '{"a": 0.725, "b": [0.333333, 7], "c": null, "d": null, "e": true}'
