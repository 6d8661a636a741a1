"""CAT034 monoradar service messages: north markers (and the antenna period).

Items (edition 1.29): I000 message type (1 = north marker, 2 = sector
crossing, ...), I010 data source (SAC/SIC), I030 time of day (1/128 s) and
I041 antenna rotation period (1/128 s).  A rotating radar sends a north
marker each time its beam passes north: successive markers give the
revolution period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mudeca.scenarios.io.asterix.fields import (
    group_uint,
    item_quantity,
    quantity_arg,
    uint_arg,
)
from mudeca.scenarios.io.asterix.specs import SECONDS_PER_DAY, spec

__all__ = ["NORTH_MARKER", "Cat034Message", "decode_cat034", "encode_cat034"]

#: I034/000 message type of a north marker.
NORTH_MARKER = 1


@dataclass(frozen=True)
class Cat034Message:
    """The fields of a CAT034 record that mudeca uses (``None``: item absent).

    Attributes
    ----------
    sac, sic : int or None
        Data source (I010).
    message_type : int or None
        I000 (1 north marker, 2 sector crossing, ...).
    time_of_day : float or None
        Seconds since midnight UTC (I030).
    rotation_period : float or None
        I041 antenna rotation period, seconds.
    """

    sac: int | None = None
    sic: int | None = None
    message_type: int | None = None
    time_of_day: float | None = None
    rotation_period: float | None = None


def decode_cat034(record: Any) -> Cat034Message:
    """The :class:`Cat034Message` of a parsed libasterix CAT034 record."""
    i000 = record.get_item("000")
    return Cat034Message(
        sac=group_uint(record, "010", "SAC"),
        sic=group_uint(record, "010", "SIC"),
        message_type=None if i000 is None else int(i000.as_uint()),
        time_of_day=item_quantity(record, "030", "s"),
        rotation_period=item_quantity(record, "041", "s"),
    )


def encode_cat034(message: Cat034Message) -> Any:
    """A libasterix CAT034 record of ``message`` (``None`` items left out).

    Raises
    ------
    EncodeError
        A value its item cannot carry (a period beyond 512 s, say).
    """
    items: dict[str, Any] = {}
    if message.message_type is not None:
        items["000"] = uint_arg(message.message_type, 8, "I034/000 message type")
    if message.sac is not None or message.sic is not None:
        items["010"] = (("SAC", uint_arg(message.sac or 0, 8, "SAC")),
                        ("SIC", uint_arg(message.sic or 0, 8, "SIC")))
    if message.time_of_day is not None:
        tod = quantity_arg(message.time_of_day, 1 / 128, 40, True, "s", "I034/030 time of day")
        raw = round(tod[0] * 128) % round(SECONDS_PER_DAY * 128)
        items["030"] = (raw / 128, "s")
    if message.rotation_period is not None:
        items["041"] = quantity_arg(message.rotation_period, 1 / 128, 16, False, "s",
                                    "I034/041 antenna rotation period")
    return spec(34).cv_record.create(items)
