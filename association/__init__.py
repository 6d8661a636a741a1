"""mudeca.association: chi-square gating and nearest-neighbour plot-to-track assignment.

The closed loop's association, one sensor scan at a time: ``gating`` gives
the chi-square gate threshold and the NIS ``d2 = nu^T S^-1 nu`` of every
track/plot pair that can be inside it (:func:`polar_nis_within`); ``assign``
gives the associators (:class:`GlobalNearestNeighbour`,
:class:`NearestNeighbour`, any :class:`Associator`) that turn the NIS and the
gate into an :class:`Assignment`; ``adsb_tracks`` associates whole pieces of
tracks with ADS-B aircraft (:func:`track_addresses`) for the absolute
registration against ADS-B.
"""

from mudeca.association.adsb_tracks import TrackAddresses, segment_labels, track_addresses
from mudeca.association.assign import (
    Assignment,
    Associator,
    GlobalNearestNeighbour,
    NearestNeighbour,
    global_nearest_neighbour,
    nearest_neighbour,
)
from mudeca.association.gating import gate_threshold, polar_nis_within

__all__ = [
    "Assignment",
    "Associator",
    "GlobalNearestNeighbour",
    "NearestNeighbour",
    "TrackAddresses",
    "gate_threshold",
    "global_nearest_neighbour",
    "nearest_neighbour",
    "polar_nis_within",
    "segment_labels",
    "track_addresses",
]
