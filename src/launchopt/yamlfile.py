"""Strict reading of YAML problem files: line numbers, unknown keys, types.

:func:`load_yaml` returns plain dicts and lists that remember the line of every key and
item; :class:`Section` reads one mapping of it, checks each value's type, and rejects any
key it was not asked for, with a did-you-mean. Every error is a :class:`ProblemError` whose
message is one line: ``file:line: dotted.key: what was expected``.
"""

from __future__ import annotations

import difflib
import math
import os
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from .errors import ProblemError
from .expr import Expression, ExpressionError, parse
from .messages import shorten

__all__ = ["ProblemError", "Section", "describe", "load_yaml", "suggestion"]


#: Largest problem file read, in bytes (the shipped ones have a few KB).
MAX_FILE_BYTES = 1_000_000

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def read_problem_text(path: str | Path) -> str:
    """The text of a problem file: only a regular file of at most :data:`MAX_FILE_BYTES`
    bytes of UTF-8 is read.

    The file is opened without blocking and checked before anything is read, so a named
    pipe, a directory or a device such as ``/dev/zero`` is an error at once, never a wait
    or an endless read.

    Raises
    ------
    ProblemError
        One line naming the file: it cannot be opened, is not a regular file, is too large,
        or is not UTF-8 text.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as err:
        raise ProblemError(f"{path}: cannot read the problem file ({err.strerror or err})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
            raise ProblemError(f"{path}: is {kind}, not a problem file (only regular files are read)")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise ProblemError(f"{path}: cannot read the problem file ({err.strerror or err})") from None
    finally:
        os.close(fd)
    if len(data) > MAX_FILE_BYTES:
        raise ProblemError(f"{path}: the problem file is larger than {MAX_FILE_BYTES} bytes (the limit)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ProblemError(f"{path}: not a text file (UTF-8): {err.reason} at byte {err.start}") from None


class _Map(dict):
    """A YAML mapping that remembers the line of itself and of each key."""

    line: int = 0
    lines: dict


class _List(list):
    """A YAML sequence that remembers the line of itself and of each item."""

    line: int = 0
    lines: list


class _Loader(yaml.SafeLoader):
    name: str
    #: keys and item indices leading to the node being constructed (for messages)
    trail: list

    def where(self, node: yaml.Node) -> str:
        """``file:line: dotted.key`` of ``node``."""
        key = "".join(k if k.startswith("[") else f".{k}" for k in self.trail).lstrip(".")
        return f"{self.name}:{node.start_mark.line + 1}: {key or 'the file'}"

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        """PyYAML's, with its errors on values that do not fit their tag (``!!int abc``,
        ``!!timestamp x``, ``!!bool maybe``, ``!!map [1]``) as one located line."""
        try:
            return super().construct_object(node, deep)
        except (ProblemError, yaml.YAMLError, RecursionError):
            raise
        except (ValueError, TypeError, AttributeError, KeyError, IndexError, OverflowError):
            tag = node.tag.rsplit(":", 1)[-1] if node.tag.startswith("tag:yaml.org,2002:") else node.tag
            raise ProblemError(f"{self.where(node)}: not a valid {shorten(tag)!r} value") from None


def _mapping(loader: _Loader, node: yaml.MappingNode) -> _Map:
    loader.flatten_mapping(node)
    out = _Map()
    out.line, out.lines = node.start_mark.line + 1, {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if not isinstance(key, str):
            raise ProblemError(f"{loader.name}:{line}: keys must be names, got {shorten(repr(key))}")
        if key in out:
            raise ProblemError(f"{loader.name}:{line}: {shorten(key)}: duplicate key (first on line {out.lines[key]})")
        loader.trail.append(shorten(key))
        out[key] = loader.construct_object(value_node, deep=True)
        loader.trail.pop()
        out.lines[key] = line
    return out


def _sequence(loader: _Loader, node: yaml.SequenceNode) -> _List:
    out = _List()
    for i, item in enumerate(node.value):
        loader.trail.append(f"[{i}]")
        out.append(loader.construct_object(item, deep=True))
        loader.trail.pop()
    out.line, out.lines = node.start_mark.line + 1, [item.start_mark.line + 1 for item in node.value]
    return out


#: Most significant digits of an integer in a problem file: a larger one is beyond the range
#: of a float (about 1.8e308) anyway, and Python refuses to convert more than 4300 digits.
MAX_INT_DIGITS = 309


def _too_large(loader: _Loader, node: yaml.ScalarNode, what: str) -> ProblemError:
    return ProblemError(f"{loader.where(node)}: the {what} {shorten(node.value, 40)!r} is too large "
                        "(a float holds at most about 1.8e308)")


def _number(construct):
    """YAML 1.1 reads ``30:40:2`` as a base-60 number (110402): keep such scalars as text (a
    grid's START:STOP:COUNT; anywhere else it is then reported as not a number). Numbers
    beyond a float's range are errors naming the key (an integer is never converted from
    more than :data:`MAX_INT_DIGITS` digits)."""

    def build(loader: _Loader, node: yaml.ScalarNode):
        if ":" in node.value:
            return node.value
        if construct is _FLOAT:
            value = construct(loader, node)
            if math.isinf(value) and "inf" not in node.value.lower():
                raise _too_large(loader, node, "number")
            return value
        digits = node.value.lstrip("+-").replace("_", "")
        base_prefix = digits[:2].lower() in ("0x", "0b", "0o")
        digits = digits[2:] if base_prefix else digits
        if len(digits.lstrip("0")) > MAX_INT_DIGITS:
            raise _too_large(loader, node, "integer")
        value = construct(loader, node)
        if abs(value) > _FLOAT_MAX:
            raise _too_large(loader, node, "integer")
        return value

    return build


_INT = yaml.constructor.SafeConstructor.construct_yaml_int
_FLOAT = yaml.constructor.SafeConstructor.construct_yaml_float
_FLOAT_MAX = 1.7976931348623157e308
_Loader.add_constructor("tag:yaml.org,2002:int", _number(_INT))
_Loader.add_constructor("tag:yaml.org,2002:float", _number(_FLOAT))
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _sequence)


def load_yaml(text: str, filename: str) -> Any:
    """Parse YAML text; syntax errors become a one-line :class:`ProblemError`."""
    loader = None
    try:
        loader = _Loader(text)
        loader.name, loader.trail = filename, []
        return loader.get_single_data()
    except RecursionError:
        raise ProblemError(f"{filename}: the YAML is nested too deeply") from None
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        line = f"{mark.line + 1}" if mark else "?"
        raise ProblemError(f"{filename}:{line}: not valid YAML: {err.problem or err.context}") from None
    except yaml.YAMLError as err:
        raise ProblemError(f"{filename}: not valid YAML: {' '.join(str(err).split())}") from None
    finally:
        if loader is not None:
            loader.dispose()


def suggestion(word: str, candidates: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` when a candidate is close (ignoring case), else ``''``."""
    by_lower = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(word.lower(), list(by_lower), n=1, cutoff=0.5)
    return f" (did you mean {by_lower[close[0]]!r}?)" if close else ""


def describe(value: Any) -> str:
    """A short description of a YAML value for error messages."""
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"the boolean {value}"
    if isinstance(value, (int, float)):
        return f"the number {shorten(str(value))}"
    if isinstance(value, str):
        return f"the string {shorten(value)!r}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return type(value).__name__


def _shown(key_path: str) -> str:
    """A dotted key as messages show it: each long key cut (see :func:`shorten`)."""
    return ".".join(shorten(part) for part in key_path.split("."))


class Section:
    """One mapping of a problem file, read key by key and then checked for leftovers.

    Parameters
    ----------
    data
        The mapping (from :func:`load_yaml`).
    filename
        For messages.
    path
        Dotted key of this mapping (``""`` at the top).
    """

    def __init__(self, data: Any, filename: str, path: str = "", line: int | None = None, locations=None):
        self.filename, self.path = filename, path
        #: dotted key -> "file:line: key" of every expression read (shared by all sub-sections)
        self.locations: dict[str, str] = {} if locations is None else locations
        if not isinstance(data, dict):
            where = f"{filename}:{line or getattr(data, 'line', '?')}"
            raise ProblemError(f"{where}: {path or 'the file'}: expected a mapping of keys, got {describe(data)}")
        self.data = data
        self.line = getattr(data, "line", line or 0)
        self._seen: set[str] = set()

    def key_path(self, key: str) -> str:
        """Dotted path of a key of this section."""
        return f"{self.path}.{key}" if self.path else key

    def line_of(self, key: str) -> int:
        """Line of a key (or of the section when the key is absent)."""
        return getattr(self.data, "lines", {}).get(key, self.line)

    def error(self, key: str | None, message: str) -> ProblemError:
        """A one-line error located at ``key`` (or at the section)."""
        if key is None:
            return ProblemError(f"{self.filename}:{self.line}: {_shown(self.path) or 'the file'}: {message}")
        return ProblemError(f"{self.filename}:{self.line_of(key)}: {_shown(self.key_path(key))}: {message}")

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> list[str]:
        """Every key of the mapping, marked as read."""
        self._seen.update(self.data)
        return list(self.data)

    def raw(self, key: str, default: Any = None, required: bool = False) -> Any:
        """The value of ``key`` as YAML gave it."""
        self._seen.add(key)
        if key not in self.data:
            if required:
                raise self.error(None, f"missing key {key!r}")
            return default
        return self.data[key]

    def text(self, key: str, default: str | None = None, required: bool = False, choices=None) -> str | None:
        """A string value, optionally one of ``choices``."""
        value = self.raw(key, default, required)
        if value is default and key not in self.data:
            return value
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {describe(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {shorten(value)!r}"
                                  f"{suggestion(value, choices)}")
        return value

    def section(self, key: str, required: bool = False) -> Section | None:
        """The sub-mapping at ``key`` (None when absent and not required)."""
        value = self.raw(key, required=required)
        if key not in self.data:
            return None
        return Section(value, self.filename, self.key_path(key), self.line_of(key), self.locations)

    def sub(self, key: str, data: Any) -> Section:
        """A section over ``data`` standing in for the (absent) key ``key``."""
        return Section(data, self.filename, self.key_path(key), self.line, self.locations)

    def expression(self, key: str, allowed: set[str], default=None) -> Expression | None:
        """The expression at ``key`` (or ``default``), using only the names in ``allowed``."""
        value = self.raw(key, default)
        if key not in self.data and default is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            raise self.error(key, f"expected a number or an expression, got {describe(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value}")
        try:
            expr = parse(value)
        except ExpressionError as err:
            raise self.error(key, str(err)) from None
        for name in sorted(expr.names - allowed):
            raise self.error(key, f"unknown name {shorten(name)!r} in {shorten(expr.text)!r}"
                                  f"{suggestion(name, allowed)}")
        self.locations[self.key_path(key)] = f"{self.filename}:{self.line_of(key)}: {_shown(self.key_path(key))}"
        return expr

    def constant(self, key: str, env: dict[str, float], allowed: set[str] | None = None, default=None) -> float | None:
        """An expression evaluated at once (in ``env``) to a finite number."""
        expr = self.expression(key, set(env) if allowed is None else allowed, default)
        if expr is None:
            return None
        try:
            value = expr.evaluate(env)
        except ExpressionError as err:
            raise self.error(key, str(err)) from None
        if not math.isfinite(value):
            raise self.error(key, f"{shorten(expr.text)!r} is {value}; expected a finite number")
        return value

    def number(self, key: str, default: float | None = None, positive: bool = False) -> float | None:
        """A plain number."""
        value = self.raw(key, default)
        if key not in self.data:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            try:
                value = float(value) if isinstance(value, str) else None
            except ValueError:
                value = None
            if value is None:
                raise self.error(key, f"expected a number, got {describe(self.data[key])}")
        try:
            value = float(value)
        except OverflowError:
            raise self.error(key, "expected a finite number, got one too large for a float") from None
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value}")
        if positive and not value > 0:
            raise self.error(key, f"expected a positive number, got {value}")
        return value

    def finish(self) -> None:
        """Reject every key that was not asked for, with a did-you-mean among those that were."""
        known = sorted(self._seen)
        for key in self.data:
            if key not in self._seen:
                hint = suggestion(key, known) or (f"; allowed keys: {', '.join(known)}" if known else "")
                if not key.isprintable():
                    raise self.error(None, f"unknown key {shorten(key)!r}{hint}")
                raise self.error(key, f"unknown key{hint}")
