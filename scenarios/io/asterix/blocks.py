"""Data blocks and records of a raw ASTERIX byte stream, each with its byte offset.

A recording is data blocks back to back, each ``CAT (1 byte) | LEN (2 bytes,
the whole block) | records``.  :func:`iter_blocks` splits the stream with
libasterix's ``RawDatablock.parse_single`` (one block at a time: its
``RawDatablock.parse`` recurses once per block and overflows Python's stack
after about a thousand blocks) and :func:`parse_records` parses one block's
records with the category's ``Record.parse`` in strict mode, record by
record, so that a failure can name the byte where its record starts
(libasterix returns a ``ValueError`` *value*, without a position).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from mudeca.scenarios.io.asterix.specs import base, spec

__all__ = ["BlockError", "DataBlock", "iter_blocks", "parse_records"]

#: libasterix's record-level messages, in words a user can act on.
_REASONS = {
    "empty fspec": "empty FSPEC",
    "fspec too big": "FSPEC longer than the category defines",
    "insufficient data, fspec": "FSPEC runs past the end of the data block",
    "fx bit set for spare item": "FSPEC marks an item the category does not define",
    "insufficient data, element": "an item runs past the end of the data block",
    "insufficient data, extended": "an item runs past the end of the data block",
    "insufficient data, repetitive": "an item runs past the end of the data block",
    "insufficient data, explicit": "an item runs past the end of the data block",
    "insufficient data, compound": "an item runs past the end of the data block",
    "insufficient data, rfs": "an item runs past the end of the data block",
}


class BlockError(Exception):
    """A malformed data block.

    Parameters
    ----------
    offset : int
        Byte offset in the file where the problem is (a block's first byte,
        or the first byte of the record that does not parse).
    reason : str
        One line, without the offset.
    resync : bool
        Whether reading can go on with the next block (``False`` when the
        block's own length is not to be trusted: the rest of the stream is lost).
    """

    def __init__(self, offset: int, reason: str, resync: bool) -> None:
        super().__init__(f"byte {offset}: {reason}")
        self.offset = offset
        self.reason = reason
        self.resync = resync


@dataclass(frozen=True, eq=False)
class DataBlock:
    """One data block: where it starts, its category, and its records' bits.

    Attributes
    ----------
    offset : int
        Byte offset of its first byte (the category) in the stream.
    category : int
        The category number.
    length : int
        Its length field: bytes of the whole block, header included.
    records : asterix.base.Bits
        The bits after the 3-byte header.
    """

    offset: int
    category: int
    length: int
    records: Any


def iter_blocks(raw: bytes) -> Iterator[DataBlock | BlockError]:
    """The data blocks of ``raw`` in order; a malformed one as a :class:`BlockError`.

    After an error whose ``resync`` is ``False`` (truncated header, a length
    below 3 or beyond the end of the stream) nothing more is yielded: the
    following block cannot be located.
    """
    b = base()
    rest = b.Bits.from_bytes(raw)
    total = len(raw)
    while len(rest):
        offset = total - len(rest) // 8
        left = total - offset
        got = b.RawDatablock.parse_single(rest)
        if isinstance(got, ValueError):
            if left < 3:
                reason = f"truncated data block header ({left} of 3 bytes)"
            else:
                n = int.from_bytes(raw[offset + 1:offset + 3], "big")
                reason = (f"data block length field {n} is below 3 (the header alone)" if n < 3
                          else f"data block length field {n} runs past the end of the file "
                               f"({left} bytes left)")
            yield BlockError(offset, reason, resync=False)
            return
        block, rest = got
        yield DataBlock(offset, block.get_category(), block.get_length(),
                        block.get_raw_records())


def parse_records(block: DataBlock) -> list[tuple[int, Any]]:
    """Parse every record of a CAT021/034/048 data block.

    Parameters
    ----------
    block : DataBlock

    Returns
    -------
    list of (int, record)
        Each record's byte offset in the stream and its libasterix ``Record``.

    Raises
    ------
    BlockError
        A record does not parse (``resync`` is ``True``: the next block is
        still found by the block's length); the offset is the record's.
    """
    b = base()
    record_cls = spec(block.category).cv_record
    bits = block.records
    n_bits = len(bits)
    start = block.offset + 3
    out: list[tuple[int, Any]] = []
    while len(bits):
        offset = start + (n_bits - len(bits)) // 8
        try:
            got = record_cls.parse(b.ParsingMode.StrictParsing, bits)
        except Exception as err:  # libasterix asserts on some malformed input
            got = ValueError(f"cannot parse ({type(err).__name__})")
        if isinstance(got, ValueError):
            msg = str(got)
            reason = _REASONS.get(msg, msg)
            raise BlockError(offset, f"CAT{block.category:03d} record {len(out) + 1} of the "
                                     f"data block at byte {block.offset}: {reason}", resync=True)
        record, bits = got
        out.append((offset, record))
    return out
