"""mudeca.association: chi-square gating and nearest-neighbour plot-to-track assignment.

``gating``: innovations (angles wrapped), NIS ``d2 = nu^T S^-1 nu``, chi-square
gate thresholds. ``assign``: greedy NN and global NN (``linear_sum_assignment``)
returning an :class:`Assignment`; :func:`associate` chains them for one scan.
"""

from mudeca.association.assign import (
    Assignment,
    associate,
    global_nearest_neighbour,
    nearest_neighbour,
)
from mudeca.association.gating import (
    gate,
    gate_threshold,
    innovations,
    log_det,
    nis_matrix,
    polar_nis_within,
    wrap_inplace,
)

__all__ = [
    "Assignment",
    "associate",
    "gate",
    "gate_threshold",
    "global_nearest_neighbour",
    "innovations",
    "log_det",
    "nearest_neighbour",
    "nis_matrix",
    "polar_nis_within",
    "wrap_inplace",
]
