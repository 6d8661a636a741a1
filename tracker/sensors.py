"""Sensors: where a radar is, how it is turned, what it measures and how noisily.

A :class:`Sensor` carries everything the measurement model needs: its position
``p_i`` and rotation ``R_i`` into the common frame (the paper's eq. 12), its
1-sigma noise ``S_i`` (eq. 3) and whether it measures elevation.  A
:class:`SensorSet` is the ordered collection with one reference radar whose
relative bias is zero by definition (``X_r = 0``).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mudeca.tracker.frames import enu_rotation, geodetic_to_common, orientation_matrix

Array = NDArray[np.float64]

COMPONENTS: tuple[str, str, str] = ("range", "azimuth", "elevation")
#: The sensor kinds of the sensors file (``kind = ...``): radars, and ADS-B sources.
RADAR, ADSB = "radar", "adsb"
SENSOR_KINDS: tuple[str, str] = (RADAR, ADSB)

#: Every bias component a sensor may estimate (CONTRACT.md section 6, "More bias
#: components"), in slot order: the polar offsets, then the range gain and the
#: clock offset.
BIAS_COMPONENTS: tuple[str, ...] = ("range", "azimuth", "elevation", "range_gain", "time")

#: Bias slots per sensor: sensor ``k``'s component ``c`` is global slot ``STRIDE k + c``.
STRIDE: int = len(BIAS_COMPONENTS)

#: File units of the bias components (CONTRACT.md sections 1 and 6).
BIAS_UNITS: dict[str, str] = {"range": "m", "azimuth": "deg", "elevation": "deg",
                              "range_gain": "ppm", "time": "s"}

#: Words for each bias component in tables and figure labels.
BIAS_NAMES: dict[str, str] = {"range": "range", "azimuth": "azimuth", "elevation": "elevation",
                              "range_gain": "range gain", "time": "clock offset"}


def bias_scale(component: int | str) -> float:
    """Factor from computation units (rad for the angles) to file units of a component."""
    c = BIAS_COMPONENTS.index(component) if isinstance(component, str) else int(component)
    return float(np.degrees(1.0)) if c in (1, 2) else 1.0


#: Slot of the range gain (ppm: ``r_meas = r_true (1 + g 1e-6) + ...``).
RANGE_GAIN: int = 3

#: Slot of the clock offset (s: a plot stamped ``t`` shows the target at ``t - time``).
TIME: int = 4


@dataclass(frozen=True, eq=False)
class Sensor:
    """One radar.

    Attributes
    ----------
    id : str
        Unique sensor name.
    position : ndarray, shape (3,)
        Site ``p_i`` in the common ENU frame, metres.
    rotation : ndarray, shape (3, 3)
        ``R_i``: sensor frame to common frame (includes the tangent-frame tilt
        of a geodetic site).
    sigma : ndarray, shape (3,)
        1-sigma noise ``(m, rad, rad)``; the elevation entry is 0 for a 2-D radar.
    is_3d : bool
        Whether the radar measures elevation.
    reference : bool
        Whether this is the reference radar.
    period : float or None
        Nominal data period in seconds.
    orientation_deg : tuple of float
        ``(yaw, pitch, roll)`` as given, degrees.
    site : tuple of float or None
        ``(lat, lon, alt)`` when the site was given geodetically.
    altitude : float
        Antenna altitude used by the 4/3-earth elevation of 2-D plots, metres.
    extra : mapping
        File keys carried along (ASTERIX ``sac``/``sic``, scenario extras).
    estimate : tuple of str or None
        The bias components to estimate, a subset of :data:`BIAS_COMPONENTS`
        (the sensors file's ``estimate`` key); None: the measured ones.
    kind : str
        ``"radar"`` (default) or ``"adsb"``: an ADS-B source, whose plots are
        WGS-84 positions, not polar measurements (:mod:`mudeca.tracker.adsb`).
        An ADS-B sensor has no site, orientation or polar noise: its
        ``position`` is zero, ``rotation`` the identity and ``sigma`` NaN, and
        every polar computation rejects it (:func:`require_radar`).
    adsb_sigma : tuple of float or None
        ADS-B sensors: the file's ``sigma = {horizontal, vertical}``, 1-sigma
        metres (the horizontal one is used when a report has no NACp).
    """

    id: str
    position: Array
    rotation: Array
    sigma: Array
    is_3d: bool = True
    reference: bool = False
    period: float | None = None
    orientation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    site: tuple[float, float, float] | None = None
    altitude: float = 0.0
    extra: Mapping[str, object] = field(default_factory=dict)
    estimate: tuple[str, ...] | None = None
    kind: str = "radar"
    adsb_sigma: tuple[float, float] | None = None

    @property
    def is_adsb(self) -> bool:
        """Whether this is an ADS-B source (``kind = "adsb"``), not a radar."""
        return self.kind == ADSB

    @property
    def n_components(self) -> int:
        """Number of measured (and bias) components: 3, or 2 for a 2-D radar."""
        return 3 if self.is_3d else 2

    @property
    def components(self) -> tuple[str, ...]:
        """Names of the measured components."""
        return COMPONENTS[: self.n_components]

    @property
    def bias_components(self) -> tuple[str, ...]:
        """Names of the estimated bias components, in slot order."""
        if self.estimate is None:
            return self.components
        return tuple(c for c in BIAS_COMPONENTS if c in self.estimate)

    @property
    def bias_index(self) -> tuple[int, ...]:
        """Slot offsets (``0..STRIDE-1``) of the estimated bias components."""
        return tuple(BIAS_COMPONENTS.index(c) for c in self.bias_components)

    @property
    def n_bias(self) -> int:
        """Number of estimated bias components."""
        return len(self.bias_components)

    @property
    def noise_cov(self) -> Array:
        """Polar noise covariance ``S_i = diag(sigma^2)`` (3 x 3, zero elevation for 2-D)."""
        return np.diag(self.sigma**2)

    def to_sensor(self, q: ArrayLike) -> Array:
        """Common-frame points ``(..., 3)`` to sensor-frame vectors, ``u = R_i^T (q - p_i)``."""
        return (np.asarray(q, dtype=float) - self.position) @ self.rotation

    def to_common(self, u: ArrayLike) -> Array:
        """Sensor-frame vectors ``(..., 3)`` to common-frame points, ``q = R_i u + p_i``."""
        return np.asarray(u, dtype=float) @ self.rotation.T + self.position


def make_sensor(
    id: str,
    *,
    sigma: Mapping[str, float],
    position: Sequence[float] | None = None,
    site: Mapping[str, float] | Sequence[float] | None = None,
    origin: tuple[float, float, float] | None = None,
    orientation: Sequence[float] = (0.0, 0.0, 0.0),
    measures: Sequence[str] = COMPONENTS,
    reference: bool = False,
    period: float | None = None,
    estimate: Sequence[str] | None = None,
) -> Sensor:
    """Build a :class:`Sensor` from its description in user units (metres, degrees).

    Parameters
    ----------
    id : str
        Sensor name.
    sigma : mapping
        1-sigma noise ``{"range": m, "azimuth": deg, "elevation": deg}``.
    position : sequence of 3 floats, optional
        Site in the common ENU frame (metres); the sensor frame is then
        parallel to the common frame before ``orientation``.
    site : mapping or sequence, optional
        Geodetic site ``{"lat", "lon", "alt"}`` (degrees, metres); needs
        ``origin``.
    origin : tuple, optional
        The common frame's geodetic origin ``(lat, lon, alt)``.
    orientation : sequence of 3 floats
        ``(yaw, pitch, roll)`` in degrees.
    measures : sequence of str
        ``["range", "azimuth", "elevation"]`` or, for a 2-D radar, without
        ``"elevation"``.
    reference : bool
        Whether this is the reference radar.
    period : float, optional
        Nominal data period, seconds.
    estimate : sequence of str, optional
        Bias components to estimate (subset of :data:`BIAS_COMPONENTS`;
        ``elevation`` only for a 3-D radar); default: the measured ones.
    """
    is_3d = "elevation" in measures
    sig = np.array(
        [
            float(sigma["range"]),
            np.radians(float(sigma["azimuth"])),
            np.radians(float(sigma["elevation"])) if is_3d else 0.0,
        ]
    )
    R_or = orientation_matrix(*[float(v) for v in orientation])
    site_t: tuple[float, float, float] | None = None
    if site is not None:
        if isinstance(site, Mapping):
            site_t = (float(site["lat"]), float(site["lon"]), float(site.get("alt", 0.0)))
        else:
            site_t = (float(site[0]), float(site[1]), float(site[2]))
        if origin is None:
            origin = site_t
        pos = geodetic_to_common(*site_t, origin)
        R = enu_rotation(site_t[0], site_t[1], origin[0], origin[1]) @ R_or
        altitude = site_t[2]
    elif position is not None:
        pos = np.asarray(position, dtype=float).reshape(3)
        R = R_or
        altitude = float(pos[2]) + (origin[2] if origin is not None else 0.0)
    else:
        raise ValueError(f"sensor {id!r}: give either 'position' or 'site'")
    return Sensor(
        id=str(id),
        position=pos,
        rotation=R,
        sigma=sig,
        is_3d=is_3d,
        reference=bool(reference),
        period=None if period is None else float(period),
        orientation_deg=tuple(float(v) for v in orientation),  # type: ignore[arg-type]
        site=site_t,
        altitude=float(altitude),
        estimate=_estimate_list(estimate, is_3d, id),
    )


def _estimate_list(estimate: Sequence[str] | None, is_3d: bool, sid: str
                   ) -> tuple[str, ...] | None:
    """Validate an ``estimate`` list (None stays None: the measured components)."""
    if estimate is None:
        return None
    est = tuple(str(c) for c in estimate)
    bad = [c for c in est if c not in BIAS_COMPONENTS]
    if bad:
        raise ValueError(f"sensor {sid!r}: unknown bias component {bad[0]!r} "
                         f"(known: {', '.join(BIAS_COMPONENTS)})")
    if len(set(est)) != len(est):
        raise ValueError(f"sensor {sid!r}: a bias component is listed twice in estimate")
    if "elevation" in est and not is_3d:
        raise ValueError(f"sensor {sid!r}: a 2-D radar cannot estimate an elevation bias")
    return tuple(c for c in BIAS_COMPONENTS if c in est)
def make_adsb_sensor(
    id: str,
    *,
    horizontal: float,
    vertical: float,
    reference: bool = False,
    period: float | None = None,
) -> Sensor:
    """An ADS-B source (``kind = "adsb"``): a :class:`Sensor` with no polar geometry.

    Parameters
    ----------
    id : str
        Sensor name.
    horizontal, vertical : float
        1-sigma position noise, metres: horizontal (used for reports without
        NACp) and vertical (geometric height).
    reference : bool
        Whether the ADS-B source is the reference (absolute registration).
    period : float, optional
        Nominal update interval, seconds.
    """
    if not (horizontal > 0.0 and vertical > 0.0):
        raise ValueError(f"sensor {id!r}: ADS-B sigma must be > 0")
    return Sensor(
        id=str(id),
        position=np.zeros(3),
        rotation=np.eye(3),
        sigma=np.full(3, np.nan),
        reference=bool(reference),
        period=None if period is None else float(period),
        kind=ADSB,
        adsb_sigma=(float(horizontal), float(vertical)),
    )


def require_radar(sensor: Sensor, what: str = "polar measurement model") -> None:
    """Raise ``ValueError`` when ``sensor`` is an ADS-B source (it has no polar geometry).

    For code that iterates sensors for polar geometry (``g(z)``, ``R_i J_i``):
    an ADS-B source must be filtered out first (:func:`mudeca.tracker.radar_subset.radar_subset`).
    """
    if sensor.is_adsb:
        raise ValueError(f"sensor {sensor.id!r} is an ADS-B source (kind = 'adsb'): it has no "
                         f"{what}; use mudeca.tracker.adsb for its plots")


@dataclass(frozen=True, eq=False)
class SensorSet:
    """An ordered set of sensors with exactly one reference.

    Attributes
    ----------
    sensors : tuple of Sensor
    origin : tuple of float or None
        Geodetic origin ``(lat, lon, alt)`` of the common frame, if any.
    """

    sensors: tuple[Sensor, ...]
    origin: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        ids = [s.id for s in self.sensors]
        if len(set(ids)) != len(ids):
            raise ValueError("sensor ids must be unique")
        n_ref = sum(s.reference for s in self.sensors)
        if n_ref != 1:
            raise ValueError(f"exactly one reference sensor is needed, found {n_ref}")

    def __iter__(self) -> Iterator[Sensor]:
        return iter(self.sensors)

    def __len__(self) -> int:
        return len(self.sensors)

    def __getitem__(self, key: int | str) -> Sensor:
        if isinstance(key, str):
            return self.sensors[self.index(key)]
        return self.sensors[key]

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self.sensors)

    def index(self, sensor_id: str) -> int:
        """Position of ``sensor_id`` in the set (``KeyError`` when unknown)."""
        for k, s in enumerate(self.sensors):
            if s.id == sensor_id:
                return k
        raise KeyError(sensor_id)

    @property
    def reference_index(self) -> int:
        return next(k for k, s in enumerate(self.sensors) if s.reference)

    @property
    def reference(self) -> Sensor:
        return self.sensors[self.reference_index]

    def with_reference(self, sensor_id: str) -> SensorSet:
        """A copy whose reference is ``sensor_id``."""
        k = self.index(sensor_id)
        return SensorSet(
            tuple(replace(s, reference=(j == k)) for j, s in enumerate(self.sensors)),
            self.origin,
        )

    # Stacked views, for vectorised code indexed by sensor number.
    @property
    def positions(self) -> Array:
        return np.array([s.position for s in self.sensors])

    @property
    def rotations(self) -> Array:
        return np.array([s.rotation for s in self.sensors])

    @property
    def sigmas(self) -> Array:
        return np.array([s.sigma for s in self.sensors])

    @property
    def is_3d(self) -> NDArray[np.bool_]:
        return np.array([s.is_3d for s in self.sensors])

    @property
    def altitudes(self) -> Array:
        return np.array([s.altitude for s in self.sensors])

    @property
    def is_adsb(self) -> NDArray[np.bool_]:
        """Which sensors are ADS-B sources (``kind = "adsb"``)."""
        return np.array([s.is_adsb for s in self.sensors], dtype=bool)
