"""The one exception type for bad user input.

:class:`InputError` means *the user's file or argument is wrong*, not that
the code is.  Its message is a single line that names the file and the row
(line number) or key at fault, so that the command line (CONTRACT.md
section 5) can print it as it is and exit with status 2, without a
traceback::

    sensors.toml: sensor[2] 'R3': unknown key 'sigmma' (did you mean 'sigma'?)
    plots.csv: line 17: range must be > 0 (got -5.0)
    plots.csv: line 9: unknown sensor 'R9'

Programming errors (a wrong argument type passed by calling code, say) stay
ordinary ``ValueError``/``TypeError`` and are allowed to show a traceback.
"""

from __future__ import annotations

__all__ = ["InputError", "InputWarning"]


class InputError(ValueError):
    """A mistake in user input (a file, a row, a key or a command-line value).

    Parameters
    ----------
    message : str
        What is wrong, already naming the file and the row or key, e.g.
        ``"plots.csv: line 17: range must be > 0 (got -5.0)"``.  Line breaks
        are folded into spaces so that ``str(err)`` is always one line.
    path : str, optional
        The file at fault, for programs that want it separately.
    line : int, optional
        The file line number at fault (header = line 1 for tables).
    key : str, optional
        The key at fault (for example ``"sigma.range"``).

    Attributes
    ----------
    path, line, key
        As given (``None`` when not given).

    Examples
    --------
    >>> err = InputError("plots.csv: line 9: unknown sensor 'R9'", path="plots.csv", line=9)
    >>> str(err)
    "plots.csv: line 9: unknown sensor 'R9'"
    >>> isinstance(err, ValueError)
    True
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        line: int | None = None,
        key: str | None = None,
    ) -> None:
        one_line = " ".join(str(message).splitlines()).strip()
        super().__init__(one_line)
        self.path = path
        self.line = line
        self.key = key

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class InputWarning(UserWarning):
    """Input that is usable but probably not what the user meant (one line, as InputError).

    The command line prints it as ``mudeca: warning: <message>`` on stderr.
    """
