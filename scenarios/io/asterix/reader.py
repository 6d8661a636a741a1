"""Reading a recording: every CAT021/034/048 record of a raw ASTERIX stream, decoded.

:func:`read_recording` walks the data blocks (:mod:`.blocks`), decodes the
records of the three categories (:mod:`.cat048`, :mod:`.cat034`,
:mod:`.cat021`) and counts the blocks of every other category.  A malformed
data block is an :class:`~mudeca.scenarios.io.errors.InputError` naming its
byte offset, or, with ``skip_invalid``, is listed in
:attr:`Recording.invalid` and left out (with its records: a block that does
not parse has no trustworthy record boundaries).  Records are numbered in
file order over the three categories (the ``record`` column, which
``convert`` writes as ``plot_id``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, fields
from typing import Any

import pandas as pd

from mudeca.scenarios.io.asterix.blocks import BlockError, DataBlock, iter_blocks, parse_records
from mudeca.scenarios.io.asterix.cat021 import Cat021Report, decode_cat021
from mudeca.scenarios.io.asterix.cat034 import Cat034Message, decode_cat034
from mudeca.scenarios.io.asterix.cat048 import Cat048Report, decode_cat048
from mudeca.scenarios.io.errors import InputError

__all__ = ["PROGRESS_MIN_BYTES", "Recording", "read_recording"]

#: Recordings at least this large show a progress bar (on a terminal).
PROGRESS_MIN_BYTES = 1_000_000

_DECODERS = {48: (decode_cat048, Cat048Report), 34: (decode_cat034, Cat034Message),
             21: (decode_cat021, Cat021Report)}


@dataclass
class Recording:
    """The decoded content of one recording.

    Attributes
    ----------
    source : str
        File name, for messages.
    size : int
        Bytes read.
    tables : dict of int to pandas.DataFrame
        Per category (48, 34, 21): one row per record, the fields of
        :class:`~.cat048.Cat048Report`, :class:`~.cat034.Cat034Message` or
        :class:`~.cat021.Cat021Report` (missing items as ``None``/NaN) plus
        ``record`` (index in file order over the three categories) and
        ``offset`` (the record's first byte).
    blocks : collections.Counter
        Valid data blocks per category (every category).
    invalid : list of dict
        ``{"offset": int, "reason": str}`` per malformed data block skipped
        (only with ``skip_invalid``).
    """

    source: str
    size: int
    tables: dict[int, pd.DataFrame]
    blocks: Counter = field(default_factory=Counter)
    invalid: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n_records(self) -> int:
        """Records of CAT021/034/048 decoded."""
        return sum(len(t) for t in self.tables.values())

    @property
    def other_categories(self) -> dict[int, int]:
        """Data blocks of categories other than 021/034/048, per category."""
        return {c: n for c, n in sorted(self.blocks.items()) if c not in _DECODERS}


def _progress(total: int, source: str, show: bool | None) -> Any:
    from tqdm import tqdm

    disable = (not show) if show is not None else total < PROGRESS_MIN_BYTES
    return tqdm(total=total, unit="B", unit_scale=True, desc=f"read {source}",
                disable=disable or None, leave=False)


def read_recording(raw: bytes, source: str, skip_invalid: bool = False,
                   progress: bool | None = None) -> Recording:
    """Decode every CAT021/034/048 record of a raw ASTERIX stream.

    Parameters
    ----------
    raw : bytes
        Concatenated data blocks (the whole file).
    source : str
        The file name used in messages.
    skip_invalid : bool
        List malformed data blocks in :attr:`Recording.invalid` and go on,
        instead of raising.
    progress : bool, optional
        Show a progress bar on stderr: ``None`` (default) for recordings of at
        least :data:`PROGRESS_MIN_BYTES` when stderr is a terminal.

    Returns
    -------
    Recording

    Raises
    ------
    InputError
        Without ``skip_invalid``, the first malformed data block: a truncated
        header, a length field below 3 or past the end of the file, or a
        record that does not parse (its FSPEC or an item running past the
        block); the message names the byte offset.
    """
    rows: dict[int, list[tuple]] = {c: [] for c in _DECODERS}  # one tuple per record
    blocks: Counter = Counter()
    invalid: list[dict[str, Any]] = []
    n_record = 0
    bar = _progress(len(raw), source, progress)
    with bar:
        for item in iter_blocks(raw):
            try:
                if isinstance(item, BlockError):
                    raise item
                block: DataBlock = item
                if block.category in _DECODERS:
                    decode = _DECODERS[block.category][0]
                    for offset, rec in parse_records(block):
                        rows[block.category].append(
                            (*vars(decode(rec)).values(), n_record, offset))
                        n_record += 1
                blocks[block.category] += 1
                bar.update(block.length)
            except BlockError as err:
                if not skip_invalid:
                    raise InputError(f"{source}: {err}", path=source) from None
                reason = err.reason if err.resync else (
                    f"{err.reason}; the rest of the file ({len(raw) - err.offset} bytes) is "
                    "not read")
                invalid.append({"offset": err.offset, "reason": reason})
    tables = {c: pd.DataFrame(rows[c], columns=[f.name for f in fields(_DECODERS[c][1])]
                              + ["record", "offset"]) for c in _DECODERS}
    return Recording(source, len(raw), tables, blocks, invalid)
