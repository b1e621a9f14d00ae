"""One-line messages that quote what the user gave: long values are cut, not echoed whole.

A message quotes an expression, a key, a ``--set`` value or a YAML scalar so that the user
sees what was meant; a value of 100 KB would make a 100 KB line. :func:`shorten` keeps the
first :data:`ECHO_LIMIT` characters of such a value and marks the cut with ``...``.
"""

from __future__ import annotations

__all__ = ["ECHO_LIMIT", "shorten"]

#: Characters of a quoted value kept in a message (then ``...``).
ECHO_LIMIT = 80


def shorten(text: str, limit: int = ECHO_LIMIT) -> str:
    """``text`` itself when it has at most ``limit`` characters, else its first ``limit``
    characters followed by ``...``.

    Parameters
    ----------
    text
        The value to quote (``str()`` of anything else).
    limit
        How many characters to keep.

    Returns
    -------
    str
        The text to put into the message (quote it with ``!r`` as before).
    """
    text = text if isinstance(text, str) else str(text)
    return text if len(text) <= limit else text[:limit] + "..."
