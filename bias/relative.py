"""The relative-bias estimate: value, covariance and what the data determine.

Layout: :data:`~mudeca.tracker.sensors.STRIDE` (five) slots per sensor,
``(range m, azimuth rad, elevation rad, range_gain ppm, time s)``, in the order
of the :class:`~mudeca.tracker.sensors.SensorSet`.  The reference radar's slots
are zero by definition (``X_r = 0``, the paper's section 2.1); a component a
sensor does not estimate (a 2-D radar's elevation; range gain and clock offset
unless its ``estimate`` list names them) and any component that the geometry
cannot determine are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.tracker.sensors import BIAS_COMPONENTS, COMPONENTS, STRIDE, SensorSet

Array = NDArray[np.float64]


#: History column of a component whose name is taken (``time`` is the estimate's time).
HISTORY_COLUMN: dict[str, str] = {"time": "time_bias"}


class RankDeficientWarning(UserWarning):
    """The data cannot determine some bias components (they are reported as ``null``)."""


@dataclass(frozen=True, eq=False)
class RelativeBias:
    """Relative bias of every sensor with respect to the reference (CONTRACT.md section 1).

    Attributes
    ----------
    sensor_ids : tuple of str
        Sensor order of the slots.
    reference : str
        The reference sensor's id.
    vector : ndarray, shape (STRIDE S,)
        ``(range m, azimuth rad, elevation rad, range_gain ppm, time s)`` per
        sensor; NaN where undetermined or not estimated; zero for the reference.
    covariance : ndarray, shape (STRIDE S, STRIDE S)
        Covariance of ``vector`` (rows/columns of undetermined slots are NaN,
        of the reference zero).
    determined : ndarray of bool, shape (S, STRIDE)
        Which slots the data determine (False for the reference, for a 2-D
        radar's elevation and for rank-deficient directions).
    time : float
        Time of the last data used (s), NaN when unknown.
    n_pairs : int
        Number of time-aligned pairs (or groups) that entered the estimate.
    excluded_adsb : tuple of str
        Addresses of aircraft whose ADS-B reports were excluded as faulty
        (:mod:`mudeca.bias.adsb_check`; with an ADS-B reference only).
    """

    sensor_ids: tuple[str, ...]
    reference: str
    vector: Array
    covariance: Array
    determined: NDArray[np.bool_]
    time: float = float("nan")
    n_pairs: int = 0
    excluded_adsb: tuple[str, ...] = ()

    @classmethod
    def zero(cls, sensors: SensorSet) -> RelativeBias:
        """The prior of the closed loop: no bias known, nothing determined."""
        S = len(sensors)
        return cls(
            sensors.ids,
            sensors.reference.id,
            np.zeros(STRIDE * S),
            np.zeros((STRIDE * S, STRIDE * S)),
            np.zeros((S, STRIDE), dtype=bool),
        )

    def index(self, sensor_id: str) -> int:
        return self.sensor_ids.index(sensor_id)

    def value(self, sensor_id: str, full: bool = False) -> Array:
        """``(range m, azimuth rad, elevation rad)`` of one sensor (NaN where undetermined).

        ``full=True``: all :data:`~mudeca.tracker.sensors.STRIDE` components, with
        ``range_gain`` (ppm) and ``time`` (s).
        """
        k = self.index(sensor_id)
        n = STRIDE if full else 3
        return self.vector[STRIDE * k : STRIDE * k + n].copy()

    def cov(self, sensor_id: str, full: bool = False) -> Array:
        """The covariance block of one sensor (3 x 3, or STRIDE x STRIDE with ``full``)."""
        k = self.index(sensor_id)
        n = STRIDE if full else 3
        return self.covariance[STRIDE * k : STRIDE * k + n, STRIDE * k : STRIDE * k + n].copy()

    def sigma(self, sensor_id: str, full: bool = False) -> Array:
        """1-sigma of each component of one sensor."""
        return np.sqrt(np.diag(self.cov(sensor_id, full)))

    @property
    def matrix(self) -> Array:
        """The bias matrix ``(S, STRIDE)`` used for compensation: undetermined slots as 0."""
        return np.nan_to_num(self.vector.reshape(-1, STRIDE), nan=0.0)

    def to_dict(self, sensors: SensorSet) -> dict[str, dict]:
        """Per-sensor biases in user units (m, deg) in the contract's JSON schema.

        2-D radars get ``elevation: None``; undetermined components are ``None``.
        ``range_gain`` (ppm) and ``time`` (s) appear only for a sensor that
        estimates them (CONTRACT.md section 6); relative to a radar reference
        they are relative too, and the reference's are zero.
        """
        out: dict[str, dict] = {}
        for k, s in enumerate(sensors):
            v = self.vector[STRIDE * k : STRIDE * k + STRIDE]
            sd = np.sqrt(np.clip(np.diag(self.covariance)[STRIDE * k : STRIDE * k + STRIDE],
                                 0.0, None))
            entry: dict[str, object] = {}
            sig: dict[str, object] = {}
            for c, name in enumerate(BIAS_COMPONENTS):
                if c >= 3 and name not in s.bias_components:
                    continue
                if name not in s.bias_components:
                    entry[name], sig[name] = None, None
                    continue
                scale = 180.0 / np.pi if c in (1, 2) else 1.0
                if s.reference:
                    entry[name], sig[name] = 0.0, 0.0
                elif not self.determined[k, c] or not np.isfinite(v[c]):
                    entry[name], sig[name] = None, None
                else:
                    entry[name] = float(v[c] * scale)
                    sig[name] = float(sd[c] * scale)
            entry["sigma"] = sig
            out[s.id] = entry
        return out


def history_frame(estimates: list[RelativeBias], sensors: SensorSet) -> pd.DataFrame:
    """History rows (CONTRACT.md section 5): one per non-reference sensor per estimate.

    Columns ``time, sensor, range, azimuth, elevation, sigma_range,
    sigma_azimuth, sigma_elevation`` in metres and degrees; NaN (written
    empty) for a 2-D radar's elevation and for undetermined components.
    When some sensor estimates ``range_gain`` (ppm) or ``time`` (s), those
    columns follow ``elevation`` (and ``sigma_elevation``), empty for the
    sensors that do not; the clock offset's column is ``time_bias`` (and
    ``sigma_time_bias``), ``time`` being the estimate's time.
    """
    extra = [c for c in BIAS_COMPONENTS[3:]
             if any(c in s.bias_components for s in sensors if not s.reference)]
    names = [*COMPONENTS, *extra]
    col = {c: HISTORY_COLUMN.get(c, c) for c in names}
    rows = []
    for est in estimates:
        d = est.to_dict(sensors)
        for s in sensors:
            if s.reference:
                continue
            e = d[s.id]
            row = {"time": est.time, "sensor": s.id}
            for c in names:
                row[col[c]] = np.nan if e.get(c) is None else e[c]
            for c in names:
                v = e["sigma"].get(c)
                row[f"sigma_{col[c]}"] = np.nan if v is None else v
            rows.append(row)
    cols = ["time", "sensor", *(col[c] for c in names), *(f"sigma_{col[c]}" for c in names)]
    return pd.DataFrame(rows, columns=cols)
