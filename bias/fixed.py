"""A registration that is given, not estimated: the closed loop compensating with known biases.

:class:`FixedBias` satisfies :class:`~mudeca.bias.protocol.BiasEstimator` but
learns nothing: the loop compensates every plot with the estimate it was given
(from the first plot on, with :class:`~mudeca.bias.loop.MuDecaLoop`'s
``initial``), so its tracks and association are those of a registered picture.
Used to re-run the loop once an absolute registration against ADS-B is known
(:func:`mudeca.bias.adsb_registration.adsb_closed_loop`); :func:`radar_estimate`
takes such an estimate's radar rows for a loop that runs on the radars only.
"""

from __future__ import annotations

import numpy as np

from mudeca.bias.protocol import AssociatedBatch
from mudeca.bias.relative import RelativeBias
from mudeca.tracker.sensors import STRIDE, SensorSet

__all__ = ["FixedBias", "radar_estimate"]


class FixedBias:
    """The bias estimator that keeps a given estimate (``name = "fixed"``).

    Parameters
    ----------
    estimate : RelativeBias
        The registration to compensate with, over the loop's sensors.
    """

    name = "fixed"

    def __init__(self, estimate: RelativeBias) -> None:
        self._estimate = estimate

    def update(self, batch: AssociatedBatch) -> None:
        """Ignore the batch (nothing is estimated)."""

    def estimate(self) -> RelativeBias:
        """The given estimate (always the same object)."""
        return self._estimate

    def finalize(self) -> RelativeBias:
        """The given estimate."""
        return self._estimate

    def reset(self) -> None:
        """Nothing to forget."""


def radar_estimate(est: RelativeBias, sensors: SensorSet, radars: SensorSet) -> RelativeBias:
    """The slots of ``radars`` (a subset of ``sensors``, same ids) of an estimate over ``sensors``.

    The values stay as they are (absolute ones stay absolute): only the
    layout changes, and the reference is that of ``radars``.
    """
    rows = [sensors.ids.index(i) for i in radars.ids]
    slots = (STRIDE * np.asarray(rows)[:, None] + np.arange(STRIDE)).reshape(-1)
    return RelativeBias(radars.ids, radars.reference.id, est.vector[slots].copy(),
                        est.covariance[np.ix_(slots, slots)].copy(),
                        est.determined[rows].copy(), est.time, est.n_pairs, est.excluded_adsb)
