"""Progress bars on stderr (tqdm): shown on a terminal only, never with ``--quiet``.

Every command that can run for more than a few seconds (``estimate``,
``fuse``, ``convert``, ``compare``) draws its bar through :func:`progress_bar`,
so that they behave alike: on stderr, off when stderr is not a terminal
(a pipe, a file, a test) or with ``--quiet``, and gone when done.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

__all__ = ["progress_bar", "show_progress"]


def show_progress(quiet: bool = False, stream: TextIO | None = None) -> bool:
    """Whether a bar is drawn: not ``quiet`` and ``stream`` (default stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    if quiet:
        return False
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def progress_bar(total: int | None, desc: str, unit: str = "it", quiet: bool = False,
                 stream: TextIO | None = None) -> Any:
    """A tqdm bar on ``stream`` (default stderr), disabled unless :func:`show_progress`.

    Parameters
    ----------
    total : int or None
        The amount of work (``None`` or 0: unknown, a counter without a bar).
    desc : str
        Its label, e.g. ``read plots.csv``.
    unit : str
        ``"B"`` (bytes, scaled as kB, MB...), ``"plots"``, ``"run"``...
    quiet : bool
        ``--quiet``: never draw.
    stream : text stream, optional
        Where to draw (default ``sys.stderr``).

    Returns
    -------
    tqdm.tqdm
        Use ``update(n)`` and ``close()`` (or as a context manager).
    """
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream
    return tqdm(total=total or None, desc=desc, unit=unit, unit_scale=True, file=stream,
                disable=not show_progress(quiet, stream), leave=False, mininterval=0.5,
                dynamic_ncols=True)
