"""The relative-bias estimate: value, covariance and what the data determine.

Layout: three slots per sensor, ``(range m, azimuth rad, elevation rad)``, in
the order of the :class:`~mudeca.tracker.sensors.SensorSet`.  The reference radar's
slots are zero by definition (``X_r = 0``, the paper's section 2.1); a 2-D
radar's elevation slot and any component that the geometry cannot determine
are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from mudeca.tracker.sensors import COMPONENTS, SensorSet

Array = NDArray[np.float64]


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
    vector : ndarray, shape (3 S,)
        ``(range m, azimuth rad, elevation rad)`` per sensor; NaN where undetermined
        or not measured; zero for the reference.
    covariance : ndarray, shape (3 S, 3 S)
        Covariance of ``vector`` (rows/columns of undetermined slots are NaN,
        of the reference zero).
    determined : ndarray of bool, shape (S, 3)
        Which slots the data determine (False for the reference, for a 2-D
        radar's elevation and for rank-deficient directions).
    time : float
        Time of the last data used (s), NaN when unknown.
    n_pairs : int
        Number of time-aligned pairs (or groups) that entered the estimate.
    """

    sensor_ids: tuple[str, ...]
    reference: str
    vector: Array
    covariance: Array
    determined: NDArray[np.bool_]
    time: float = float("nan")
    n_pairs: int = 0

    @classmethod
    def zero(cls, sensors: SensorSet) -> RelativeBias:
        """The prior of the closed loop: no bias known, nothing determined."""
        S = len(sensors)
        return cls(
            sensors.ids,
            sensors.reference.id,
            np.zeros(3 * S),
            np.zeros((3 * S, 3 * S)),
            np.zeros((S, 3), dtype=bool),
        )

    def index(self, sensor_id: str) -> int:
        return self.sensor_ids.index(sensor_id)

    def value(self, sensor_id: str) -> Array:
        """``(range m, azimuth rad, elevation rad)`` of one sensor (NaN where undetermined)."""
        k = self.index(sensor_id)
        return self.vector[3 * k : 3 * k + 3].copy()

    def cov(self, sensor_id: str) -> Array:
        """The 3 x 3 covariance block of one sensor."""
        k = self.index(sensor_id)
        return self.covariance[3 * k : 3 * k + 3, 3 * k : 3 * k + 3].copy()

    def sigma(self, sensor_id: str) -> Array:
        """1-sigma of each component of one sensor."""
        return np.sqrt(np.diag(self.cov(sensor_id)))

    @property
    def matrix(self) -> Array:
        """The bias matrix ``(S, 3)`` used for compensation: undetermined slots as 0."""
        return np.nan_to_num(self.vector.reshape(-1, 3), nan=0.0)

    def to_dict(self, sensors: SensorSet) -> dict[str, dict]:
        """Per-sensor biases in user units (m, deg) in the contract's JSON schema.

        2-D radars get ``elevation: None``; undetermined components are ``None``.
        """
        out: dict[str, dict] = {}
        for k, s in enumerate(sensors):
            v = self.vector[3 * k : 3 * k + 3]
            sd = np.sqrt(np.clip(np.diag(self.covariance)[3 * k : 3 * k + 3], 0.0, None))
            entry: dict[str, object] = {}
            sig: dict[str, object] = {}
            for c, name in enumerate(COMPONENTS):
                if name not in s.components:
                    entry[name], sig[name] = None, None
                    continue
                scale = 1.0 if c == 0 else 180.0 / np.pi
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
    """
    rows = []
    for est in estimates:
        d = est.to_dict(sensors)
        for s in sensors:
            if s.reference:
                continue
            e = d[s.id]
            row = {"time": est.time, "sensor": s.id}
            for c in COMPONENTS:
                row[c] = np.nan if e[c] is None else e[c]
            for c in COMPONENTS:
                v = e["sigma"][c]
                row[f"sigma_{c}"] = np.nan if v is None else v
            rows.append(row)
    cols = ["time", "sensor", *COMPONENTS, *(f"sigma_{c}" for c in COMPONENTS)]
    return pd.DataFrame(rows, columns=cols)
