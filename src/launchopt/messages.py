"""One-line messages that quote what the user gave: long values are cut, not echoed whole.

A message quotes an expression, a key, a ``--set`` value or a YAML scalar so that the user
sees what was meant; a value of 100 KB would make a 100 KB line. :func:`shorten` keeps the
first :data:`ECHO_LIMIT` characters of such a value and marks the cut with ``...``;
:func:`one_line` is the command line's last guard over a whole message.
"""

from __future__ import annotations

import re

__all__ = ["ECHO_LIMIT", "LINE_LIMIT", "WORD_LIMIT", "shorten", "one_line"]

#: Characters of a quoted value kept in a message (then ``...``).
ECHO_LIMIT = 80

#: Longest message line the command line prints (then ``...``).
LINE_LIMIT = 1000

#: Longest run without a space that :func:`one_line` leaves whole (longer than any sane path).
WORD_LIMIT = 300

_LONG_WORD = re.compile(rf"\S{{{WORD_LIMIT + 1},}}")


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


def one_line(message: str, limit: int = LINE_LIMIT) -> str:
    """``message`` on one line: line breaks become spaces, any run of more than
    ``WORD_LIMIT`` characters without a space is cut to ``ECHO_LIMIT`` characters and ``...``,
    and the whole is cut to ``limit`` characters."""
    text = " ".join(str(message).splitlines())
    text = _LONG_WORD.sub(_cut_word, text)
    return shorten(text, limit)


def _cut_word(match: re.Match) -> str:
    word = match.group()
    core = word.rstrip(":;,.'\")]}")  # the punctuation that ends it stays: 'aaa...': or 'aaa...';
    return core[:ECHO_LIMIT] + "..." + word[len(core):]
