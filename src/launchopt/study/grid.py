"""The cases of a what-if study and the continuation paths that solve them.

A grid is the product of axes (a named parameter and its values). Its cases are numbered in
row-major order of the axes as given. The continuation plan solves neighbours one after the
other, each warm-started from the last optimum before it:

- one axis: contiguous paths of at most :data:`PATH_LENGTH` cases, each started cold;
- more axes: the *spine* (every case at the first value of the longest axis, in snake order
  over the others) is one path started cold; then each *row* (one spine case and the rest of
  the longest axis) is a path warm-started from its spine case.

The plan depends only on the grid, never on the back end or the number of workers, so every
back end solves every case from the same warm start and returns the same results.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from ..designfile import MAX_CASES, parse_range
from ..messages import shorten
from ..yamlfile import ProblemError

#: Longest path of a one-axis grid (each path starts cold; shorter paths share better).
PATH_LENGTH = 25



@dataclass(frozen=True)
class Axis:
    """A swept named parameter and its values."""

    name: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class Case:
    """One point of the grid: its number and the parameter values."""

    index: int
    values: Mapping[str, float]


@dataclass(frozen=True)
class Path:
    """Cases solved one after the other; the first warm-starts from case ``warm_from``
    (None: cold)."""

    cases: tuple[Case, ...]
    warm_from: int | None = None


def parse_axis(text: str, option: str = "--grid") -> Axis:
    """``NAME=START:STOP:COUNT`` or ``NAME=V1,V2,...`` -> :class:`Axis`."""
    name, sep, spec = str(text).partition("=")
    if not sep or not name.strip():
        raise ProblemError(f"{option} {shorten(str(text))!r}: expected NAME=START:STOP:COUNT, e.g. {option} K=0:15:20")
    return Axis(name.strip(), parse_range(spec, f"{option} {shorten(name.strip())}"))


class Grid:
    """The product of axes, its cases and its continuation plan."""

    def __init__(self, axes: Sequence[Axis]):
        if not axes:
            raise ProblemError("a sweep needs at least one axis (--grid NAME=START:STOP:COUNT)")
        names = [a.name for a in axes]
        for name in names:
            if names.count(name) > 1:
                raise ProblemError(f"--grid {name}: given twice")
        size = math.prod(len(a.values) for a in axes)
        if size > MAX_CASES:
            raise ProblemError(f"the grid has {size} cases, more than {MAX_CASES}: use fewer values")
        self.axes = tuple(axes)
        self.names = tuple(names)
        self.shape = tuple(len(a.values) for a in axes)
        self.size = size

    def case(self, index: int) -> Case:
        """The case with this number (row-major over the axes as given)."""
        point = []
        for n in reversed(self.shape):
            index, k = divmod(index, n)
            point.append(k)
        return self._case(tuple(reversed(point)))

    def _case(self, point: Sequence[int]) -> Case:
        index = 0
        for k, n in zip(point, self.shape):
            index = index * n + k
        return Case(index, {a.name: a.values[k] for a, k in zip(self.axes, point)})

    @property
    def cases(self) -> list[Case]:
        """Every case, by number."""
        return [self.case(i) for i in range(self.size)]

    def to_dict(self) -> dict:
        """JSON-ready description (kept in a results store)."""
        return {a.name: list(a.values) for a in self.axes}

    def plan(self) -> tuple[list[Path], list[Path]]:
        """(first paths, then paths): the second list warm-starts from cases of the first."""
        if len(self.axes) == 1:
            cases = self.cases
            return [Path(tuple(cases[i:i + PATH_LENGTH])) for i in range(0, len(cases), PATH_LENGTH)], []
        inner = max(range(len(self.shape)), key=lambda i: (self.shape[i], i))  # the longest axis, last on ties
        outer = [i for i in range(len(self.shape)) if i != inner]
        spine = []
        for point in _snake([self.shape[i] for i in outer]):
            full = [0] * len(self.shape)
            for i, k in zip(outer, point):
                full[i] = k
            spine.append(full)
        rows = []
        for full in spine:
            row = []
            for k in range(1, self.shape[inner]):
                point = list(full)
                point[inner] = k
                row.append(self._case(point))
            if row:
                rows.append(Path(tuple(row), warm_from=self._case(full).index))
        return [Path(tuple(self._case(p) for p in spine))], rows


def _snake(shape: Sequence[int]) -> Iterable[tuple[int, ...]]:
    """Every point of the grid ``shape`` such that neighbours differ by one step of one axis
    (boustrophedon order)."""
    if len(shape) == 1:
        yield from ((k,) for k in range(shape[0]))
        return
    for j, head in enumerate(_snake(shape[:-1])):
        last = range(shape[-1]) if j % 2 == 0 else reversed(range(shape[-1]))
        yield from (head + (k,) for k in last)


def grid_from_mapping(block: Mapping[str, object], where: str) -> list[Axis]:
    """Axes from a ``sweep: grid:`` mapping (NAME: START:STOP:COUNT, a list or a number)."""
    axes = []
    for name, spec in block.items():
        if isinstance(spec, (list, tuple)):
            spec = ",".join(str(v) for v in spec)
        axes.append(Axis(str(name), parse_range(str(spec), f"{where}.{name}")))
    return axes
