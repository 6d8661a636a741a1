"""Track-management rules: a track's status, initiation and M-of-N confirmation, deletion.

- :class:`TrackStatus`: tentative or confirmed;
- :class:`Initiator` turns unassociated plots into *tentative* tracks (one-point
  initiation with a wide velocity prior: the second plot then fixes the
  velocity, as two-point differencing would) and holds the M-of-N
  confirmation rule;
- :class:`Deleter` says which tracks to drop after consecutive misses or a
  long coast.

:class:`mudeca.tracker.tracks.TrackTable` applies them to its tracks.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from mudeca.tracker import compiled
from mudeca.tracker.init_kernel import all_radars_3d, initial_state_3d, stacked
from mudeca.tracker.measurement import EFFECTIVE_EARTH_RADIUS, polar_jacobian
from mudeca.tracker.motion import DIM_X
from mudeca.tracker.plots import PlotArrays, PlotGeometry, plot_geometry
from mudeca.tracker.sensors import SensorSet

Array = NDArray[np.float64]


class TrackStatus(IntEnum):
    """Life stage of a track."""

    TENTATIVE = 0
    CONFIRMED = 1


@dataclass(frozen=True)
class Initiator:
    """Start tentative tracks from plots; decide their confirmation (M of N).

    A plot ``z`` of sensor ``i`` starts a track at its common-frame point with
    the plot's noise carried through the measurement Jacobian::

        x0 = [R_i g(z) + p_i, 0, 0, 0]
        P0 = blockdiag(A_i S_i A_i^T (+ V V^T for 2-D), (v_max^2 / 3) I_3)

    with ``q = R_i g(z) + p_i`` and ``A_i = R_i J_i`` from
    :func:`mudeca.tracker.plots.plot_geometry` (``P0`` is rebuilt from ``A`` so that
    the height knobs below are this class's own).  A 2-D radar's plot sits at
    the elevation implied by its ``altitude``, or at zero elevation without
    one (CONTRACT.md section 1); ``A``'s range column then carries ``de/dr``
    and its unknown height enters along the elevation direction,
    ``V = R_i J_i[:, e] sigma_e`` with ``sigma_e = sigma_h de/dh``
    (``de/dh = (R_e + h_t) / (r (R_e + h_s) cos e)``, or ``1 / r`` without an
    altitude) and ``sigma_h`` = ``altitude_std`` or ``vertical_std_2d``.

    Parameters
    ----------
    max_speed : float
        Speed bound, m/s; each velocity axis starts with std ``max_speed / sqrt(3)``.
    vertical_std_2d : float
        Height std of a 2-D plot without altitude, metres.
    altitude_std : float
        Height std of a 2-D plot with an altitude (Mode C quantisation and the
        4/3-earth model), metres.
    confirm_m, confirm_n : int
        Confirm a tentative track when at least ``confirm_m`` of its last
        ``confirm_n`` opportunities (the initiating plot counts as the first)
        were hits.  ``confirm_m = confirm_n = 2`` is two-point confirmation.
        A tentative track that has had ``confirm_n`` opportunities without
        being confirmed is deleted.
    """

    max_speed: float = 700.0
    vertical_std_2d: float = 3000.0
    altitude_std: float = 30.0
    confirm_m: int = 3
    confirm_n: int = 5

    def __post_init__(self) -> None:
        if not 1 <= self.confirm_m <= self.confirm_n <= 62:
            raise ValueError("need 1 <= confirm_m <= confirm_n <= 62")

    def initial_state(
        self,
        plots: PlotArrays,
        sensors: SensorSet,
        geometry: PlotGeometry | None = None,
    ) -> tuple[Array, Array, Array]:
        """States of the tracks started by ``plots``.

        Parameters
        ----------
        plots : PlotArrays
            The unassociated plots, one track each.
        sensors : SensorSet
        geometry : PlotGeometry, optional
            ``plot_geometry(plots, sensors, z)`` when already computed (for
            example of bias-compensated values); computed from ``plots.z``
            otherwise.

        Returns
        -------
        x0 : ndarray, shape (k, 6)
        P0 : ndarray, shape (k, 6, 6)
        t0 : ndarray, shape (k,)
            The plot times.
        """
        s = plots.sensor
        if geometry is None and compiled.USE and len(plots):
            if all_radars_3d(sensors):
                fast = True
            else:
                is_3d, is_adsb = stacked(sensors)[:2]
                fast = bool(is_3d[s].all() and not is_adsb[s].any())
        else:
            fast = False
        if fast:
            x0, P0 = initial_state_3d(plots.z, s, sensors, self.max_speed**2 / 3.0)
            return x0, P0, np.asarray(plots.time, dtype=float).copy()
        geom = plot_geometry(plots, sensors) if geometry is None else geometry
        k = len(plots)
        x0 = np.zeros((k, DIM_X))
        x0[:, :3] = geom.q
        P0 = np.zeros((k, DIM_X, DIM_X))
        # C = (R J) S (R J)^T from the geometry's A = R J (2-D: range column through de/dr,
        # no elevation column, and no elevation noise since sigma_e = 0)
        A = geom.A
        P0[:, :3, :3] = np.einsum("nij,nj,nkj->nik", A, sensors.sigmas[s] ** 2, A)
        two_d = ~sensors.is_3d[s]
        if np.any(two_d):
            z3 = geom.z3[two_d]
            r, e = z3[:, 0], z3[:, 2]
            R = sensors.rotations[s[two_d]]
            dq_de = np.einsum("nij,nj->ni", R, polar_jacobian(z3)[:, :, 2])  # R J[:, e]
            alt = plots.altitude[two_d]
            has = np.isfinite(alt)
            # sigma_e = sigma_h de/dh, de/dh = (R_e + h_t) / (r (R_e + h_s) cos e); 1/r at e = 0
            de_dh = np.where(
                has,
                (EFFECTIVE_EARTH_RADIUS + np.where(has, alt, 0.0))
                / (r * (EFFECTIVE_EARTH_RADIUS + sensors.altitudes[s[two_d]]) * np.cos(e)),
                1.0 / r,
            )
            sig_e = np.where(has, self.altitude_std, self.vertical_std_2d) * de_dh
            P0[two_d, :3, :3] += np.einsum("ni,nj->nij", dq_de, dq_de) * (sig_e**2)[:, None, None]
        v_var = self.max_speed**2 / 3.0
        P0[:, 3:, 3:] = np.eye(3) * v_var
        return x0, P0, np.asarray(plots.time, dtype=float).copy()


@dataclass(frozen=True)
class Deleter:
    """Which tracks to delete.

    Parameters
    ----------
    tentative_max_misses : int
        A tentative track is deleted after this many consecutive misses.
    max_misses : int
        A confirmed track is deleted after this many consecutive missed
        opportunities ...
    max_coast : float
        ... or when it has had no update for more than this many seconds ...
    max_coast_revolutions : float
        ... where a track seen only by slow radars may coast this many of the
        longest revisit period among the radars that have seen it (a 12 s
        en-route radar: 36 s at the default).
    """

    tentative_max_misses: int = 2
    max_misses: int = 5
    max_coast: float = 10.0
    max_coast_revolutions: float = 3.0

    def coast_limit(self, revisit: Array) -> Array:
        """Per track, the longest coast allowed (s): ``max(max_coast, revolutions x revisit)``.

        ``revisit`` is each track's longest revisit period among the radars that
        have seen it (NaN when none has a period).
        """
        return np.fmax(self.max_coast, self.max_coast_revolutions * revisit)

    def to_delete(
        self,
        status: NDArray[np.int8],
        misses: NDArray[np.int64],
        last_update: Array,
        now: float,
        coast_limit: Array | None = None,
    ) -> NDArray[np.bool_]:
        """Boolean mask of the tracks to delete at time ``now``.

        ``coast_limit`` (per track, s; default ``max_coast``) from :meth:`coast_limit`.
        """
        tentative = status == TrackStatus.TENTATIVE
        limit = np.where(tentative, self.tentative_max_misses, self.max_misses)
        coast = self.max_coast if coast_limit is None else coast_limit
        return (misses >= limit) | (now - last_update > coast)

    def none_to_delete(
        self,
        status: NDArray[np.int8],
        misses: NDArray[np.int64],
        last_update: Array,
        now: float,
    ) -> bool:
        """A cheap sufficient test that :meth:`to_delete` selects nothing.

        Every track confirmed, none at the confirmed miss limit, none coasting
        longer than ``max_coast`` (the shortest coast limit): three reductions
        instead of the mask (the per-scan hot path).  False for a subclass that
        redefines :meth:`to_delete` without redefining this.
        """
        if type(self).to_delete is not Deleter.to_delete:
            return False
        return bool(status.all() and misses.max() < self.max_misses
                    and now - last_update.min() <= self.max_coast)
