"""The ASTERIX editions mudeca reads and writes, and the units of their items.

The categories come from `libasterix <https://pypi.org/project/libasterix/>`_
(``asterix.generated``, one class per category edition); this module picks the
editions and loads them lazily (importing ``asterix.generated`` takes about a
second, so nothing imports it until a recording is read or written).

=========  =========  ==============================================
category   edition    what mudeca uses
=========  =========  ==============================================
CAT048     1.32       monoradar target reports (plots)
CAT034     1.29       monoradar service messages (north markers)
CAT021     2.7        ADS-B target reports (the 2.x UAP, 2.1-2.7)
=========  =========  ==============================================

Resolutions (least significant bits) of the items used, in the units of
the plots table (:data:`RESOLUTION`): time of day 1/128 s, rho 1/256 NM
(1852/256 m), theta 360/2^16 degrees, flight level 1/4 FL (25 ft), 3-D height
25 ft, WGS-84 position 180/2^30 degrees (I021/131; 180/2^23 in I021/130),
geometric height 6.25 ft.
"""

from __future__ import annotations

from functools import cache
from typing import Any

__all__ = [
    "CATEGORIES",
    "FT",
    "MAX_RHO_NM",
    "NM",
    "RESOLUTION",
    "SECONDS_PER_DAY",
    "base",
    "spec",
]

#: Metres per nautical mile and per foot (exact, by definition).
NM = 1852.0
FT = 0.3048
#: Seconds per day: the time of day wraps at midnight.
SECONDS_PER_DAY = 86400.0
#: Largest range that I048/040 can carry: 16 bits of 1/256 NM.
MAX_RHO_NM = (2**16 - 1) / 256.0

#: The editions read and written, by category number.
CATEGORIES: dict[int, str] = {48: "Cat_048_1_32", 34: "Cat_034_1_29", 21: "Cat_021_2_7"}

#: One least significant bit of each quantity, in the plots table's units (m, deg, s).
RESOLUTION: dict[str, float] = {
    "time": 1.0 / 128.0,
    "range": NM / 256.0,
    "azimuth": 360.0 / 2**16,
    "flight_level_m": 25.0 * FT,
    "height_3d_m": 25.0 * FT,
    "latlon_hr_deg": 180.0 / 2**30,
    "latlon_deg": 180.0 / 2**23,
    "geometric_height_m": 6.25 * FT,
}


@cache
def spec(category: int) -> Any:
    """The libasterix class of ``category``'s edition (:data:`CATEGORIES`).

    Parameters
    ----------
    category : int
        21, 34 or 48.

    Returns
    -------
    type
        An ``asterix.generated`` category class (``.cv_record`` builds and
        parses records, ``.create(records)`` builds a data block).
    """
    import asterix.generated as generated

    return getattr(generated, CATEGORIES[category])


def base() -> Any:
    """The ``asterix.base`` module (``Bits``, ``RawDatablock``, ``ParsingMode``)."""
    import asterix.base as asterix_base

    return asterix_base
