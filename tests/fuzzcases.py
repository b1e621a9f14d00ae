"""Mutated problem files for the fuzz test (``tests/test_fuzz.py``) and ``scripts/fuzz.py``.

Every case is built from one of the shipped problem files (``problems/``) by one to three
mutations of its values (huge, tiny, negative, not-a-number strings, long strings, deep
nesting, other types; or a number scaled by a plausible factor), of its structure (keys
dropped, duplicated, renamed, sections swapped or moved) or of its raw bytes (flipped, cut,
inserted, tabs, YAML tags and aliases), and is run by ``launchopt simulate``, or a small
share by ``launchopt solve`` with a small iteration budget. A case depends only on ``(seed, index)``, so
any case can be rebuilt alone.

What every case must end in (:func:`verdict`): exit 0, 2, 3 or 4 within a time limit; when
it is not 0, one line on stderr besides the progress line ``solve`` prints (``NAME: solving
...``), when it is 0 nothing but that line; never a traceback or an internal error.
"""

from __future__ import annotations

import copy
import random
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "problems").rglob("*.yaml"))

#: Design problems solved in a few tenths of a second with the budget below (solve cases).
SOLVE_BASES = (
    "dumbbell_min_pulse",
    "dumbbell_min_pulse_paper",
    "floating_arm_release",
    "vehicle_trebuchet_release",
    "vehicle_trebuchet_counterweight",
)

#: Solver keys given to every solve case (unless a mutation changes them afterwards).
SOLVE_BUDGET = {"max_iter": 20, "starts": 1, "refinements": 1, "jit": False}

#: Exit codes a case may end in.
ALLOWED_EXITS = (0, 2, 3, 4)

#: stderr lines that are progress, not messages.
PROGRESS = re.compile(r"^\S.*: solving \.\.\.$")

_NUMBERS: list[Any] = [
    0,
    -0.0,
    1,
    -1,
    2,
    -2.5,
    1e6,
    -1e6,
    1e12,
    -1e12,
    1e100,
    1e300,
    -1e300,
    1e308,
    -1.7976931348623157e308,
    1e-300,
    5e-324,
    -1e-12,
    3,
    10**30,
    12345678901234567890,
    float("nan"),
    float("inf"),
    float("-inf"),
]
_TEXTS: list[str] = [
    "1e309",
    "-1e309",
    "1e400",
    "10**400",
    "1e308*10",
    "2**2000",
    "exp(1000)",
    "-exp(800)",
    "1e-320",
    "nan",
    "NaN",
    ".nan",
    "inf",
    "-inf",
    "Infinity",
    "0/0",
    "1/0",
    "-1/0",
    "sqrt(-1)",
    "log(0)",
    "log(-1)",
    "acos(2)",
    "asin(-3)",
    "atan2(0, 0)",
    "0**-1",
    "(-8)**(1/3)",
    "tan(pi/2)",
    "1e-300*1e-300",
    "min(1e308*10, 1)",
    "max(-1, 2)",
    "",
    " ",
    "K",
    "pi",
    "pi/2",
    "-pi",
    "t_release",
    "J1",
    "range",
    "target",
    "m1 + m2",
    "K*1e300",
    "h/0",
    "sin",
    "sin()",
    "sin(1, 2)",
    "foo(1)",
    "__import__('os').system('true')",
    "().__class__",
    "a.b",
    "x[0]",
    "'s'",
    '"s"',
    "lambda: 1",
    "K K",
    "1 +",
    "=",
    "==",
    "range == 1",
    "1 <= 2",
    "K = 5",
    "1,2",
    "[1]",
    "{a: 1}",
    "1 ^ 2 ^ 3",
    "\x00",
    "\x7f",
    "é",
    "\u202e",
    "\U0001f4a5",
    "K\n+1",
    "\t",
    "${K}",
    "0x10",
    "0b11",
    "1_000",
    "1:2:3",
    "0:15:20",
    "20,40,60",
    "1:2",
    "a:b:c",
    "0:1:0",
    "0:1:100000000000",
    "yes",
    "no",
    "null",
    "~",
    "true",
]
_LONG: list[Any] = [
    "a" * 100_000,
    "x" * 3000,
    "1" * 1999,
    "1" * 5000,
    "(" * 300 + "1" + ")" * 300,
    "(" * 45 + "1" + ")" * 45,
    "-" * 500 + "1",
    "2**" * 300 + "2",
    "+".join(["1"] * 900),
    "+".join(["K"] * 150),
    "sin(" * 60 + "1" + ")" * 60,
    "*".join(["(" + "+".join(["1"] * 150) + ")"] * 4),
    " " * 5000 + "1",
]


def _deep(kind: str, depth: int) -> Any:
    value: Any = 1
    for _ in range(depth):
        value = [value] if kind == "list" else {"a": value}
    return value


_TYPES: list[Any] = [
    None,
    True,
    False,
    [],
    {},
    [1, 2],
    {"a": 1},
    [[[]]],
    {"lower": 0, "upper": 1},
    ["range == 1"],
    _deep("list", 60),
    _deep("dict", 60),
    _deep("list", 300),
]

_KEYS = [
    "lower",
    "upper",
    "guess",
    "K",
    "law",
    "split",
    "name",
    "preset",
    "params",
    "initial",
    "pulses",
    "release",
    "drag",
    "ground",
    "solver",
    "design",
    "expect",
    "sweep",
    "grid",
    "store",
    "minimize",
    "maximize",
    "subject_to",
    "variables",
    "custom",
    "points",
    "mass",
    "x",
    "y",
    "integrator",
    "rtol",
    "atol",
    "step",
    "output_step",
    "max_flight_time",
    "transcription",
    "intervals",
    "steps",
    "degree",
    "hessian",
    "starts",
    "scan",
    "tol",
    "max_iter",
    "verify_tol",
    "refinements",
    "jit",
    "value",
    "set",
    "status",
    "source",
    "directions",
    "coordinates",
    "parameters",
    "gravity",
    "potential",
    "kinetic",
    "spin",
    "payload",
    "range_from",
    "links",
    "markers",
    "title",
    "description",
]


@dataclass(frozen=True)
class Case:
    """One mutated problem file and the command that runs it.

    Attributes
    ----------
    index
        Its number (with the seed, all it depends on).
    base
        The shipped file it was built from, relative to the repository.
    mutations
        What was done to it, in order (for reports).
    command
        ``simulate`` or ``solve``.
    data
        The file's bytes.
    extra
        More arguments (``--set NAME=VALUE``).
    """

    index: int
    base: str
    mutations: tuple[str, ...]
    command: str
    data: bytes
    extra: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """A file name for the case (the base's stem, so that messages name a problem)."""
        return f"{Path(self.base).stem}-{self.index}.yaml"

    def argv(self, path: str | Path) -> list[str]:
        """The command line of the case, without the program."""
        return [self.command, str(path), *self.extra]


# -- walking a document ---------------------------------------------------------------------


def _slots(doc: Any, path: tuple = ()) -> list[tuple]:
    """Paths of every mapping value and list item in ``doc``."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for key, value in items:
        out.append(path + (key,))
        out.extend(_slots(value, path + (key,)))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def _set(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    _get(doc, path[:-1])[path[-1]] = value
    return doc


def _label(path: tuple) -> str:
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".") or "<top>"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:40] + f"...({len(text)} chars)"


# -- mutations of the document ----------------------------------------------------------------


def _new_value(rng: random.Random, old: Any) -> Any:
    pool = rng.choices([_NUMBERS, _TEXTS, _LONG, _TYPES, "scaled"], weights=[20, 20, 10, 15, 35])[0]
    if pool == "scaled":
        if isinstance(old, (int, float)) and not isinstance(old, bool):
            return old * rng.choice([-1, 0, 1e-12, 1e-6, 10, 1e6, 1e200])
        if isinstance(old, str):
            return rng.choice(
                [
                    f"-({old})",
                    f"({old})*1e300",
                    f"({old})/0",
                    f"({old}) + ",
                    old * 2,
                    old[::-1],
                    old.upper(),
                    old + "_",
                    f"sqrt(-({old}))",
                ]
            )
        pool = _TEXTS
    return copy.deepcopy(rng.choice(pool))


def mutate_value(rng: random.Random, doc: Any) -> tuple[Any, str]:
    """Replace one value (anywhere) with a huge, tiny, negative, not-a-number, long, deep or
    other-typed one."""
    slots = _slots(doc)
    if not slots:
        return rng.choice(_TYPES + _TEXTS), "document replaced by a value"
    path = rng.choice(slots)
    value = _new_value(rng, _get(doc, path))
    return _set(doc, path, value), f"value {_label(path)} = {_short(value)}"


def perturb(rng: random.Random, doc: Any) -> tuple[Any, str]:
    """Scale one number (or expression) by a plausible factor: a file that still makes sense,
    so that the throw and the solver run on it."""
    slots = [
        p for p in _slots(doc) if isinstance(_get(doc, p), (int, float, str)) and not isinstance(_get(doc, p), bool)
    ]
    if not slots:
        return mutate_value(rng, doc)
    path = rng.choice(slots)
    old = _get(doc, path)
    factor = rng.choice([-1, 0, 0.01, 0.1, 0.5, 0.9, 1.1, 2, 10, 100, 1e4])
    value = old * factor if isinstance(old, (int, float)) else f"({old})*{factor}"
    return _set(doc, path, value), f"perturbed {_label(path)} = {_short(value)}"


def _mappings(doc: Any) -> list[tuple]:
    paths = [()] if isinstance(doc, dict) else []
    return paths + [p for p in _slots(doc) if isinstance(_get(doc, p), dict)]


def mutate_structure(rng: random.Random, doc: Any) -> tuple[Any, str]:
    """Drop, rename, add, swap, move or wrap keys and sections."""
    maps = [p for p in _mappings(doc) if _get(doc, p)]
    if not maps:
        return {"model": doc}, "document wrapped under model"
    where = rng.choice(maps)
    mapping = _get(doc, where)
    key = rng.choice(list(mapping))
    kind = rng.choice(["drop", "rename", "add", "swap", "move", "wrap", "unwrap", "empty", "list"])
    label = _label(where + (key,))
    if kind == "drop":
        del mapping[key]
        return doc, f"dropped {label}"
    if kind == "rename":
        new = rng.choice(
            [
                key.upper(),
                key[:-1],
                key + "s",
                key[::-1],
                "_" + key,
                key.replace("_", "-"),
                rng.choice(_KEYS),
                "a" * 5000,
                "é" + key,
                " " + key,
                "",
                "1",
            ]
        )
        if new in mapping:
            new = new + "2"
        mapping[new] = mapping.pop(key)
        return doc, f"renamed {label} to {_short(new)}"
    if kind == "add":
        new = rng.choice(_KEYS + ["unknown", "x" * 300])
        mapping[new] = _new_value(rng, None)
        return doc, f"added {_label(where + (new,))} = {_short(mapping[new])}"
    if kind == "swap":
        other = rng.choice(list(mapping))
        mapping[key], mapping[other] = mapping[other], mapping[key]
        return doc, f"swapped {label} and {_label(where + (other,))}"
    if kind == "move":
        target = rng.choice(_mappings(doc))
        if target[: len(where) + 1] == where + (key,):  # not into itself
            target = ()
        value = mapping.pop(key)
        _get(doc, target)[key if rng.random() < 0.5 else rng.choice(_KEYS)] = value
        return doc, f"moved {label} under {_label(target)}"
    if kind == "wrap":
        mapping[key] = [mapping[key]]
        return doc, f"wrapped {label} in a list"
    if kind == "unwrap" and isinstance(mapping[key], (list, dict)) and mapping[key]:
        inner = mapping[key]
        mapping[key] = inner[0] if isinstance(inner, list) else next(iter(inner.values()))
        return doc, f"unwrapped {label}"
    if kind == "list":
        return list(doc.items()) if isinstance(doc, dict) else [doc], "document made a list"
    mapping[key] = {} if isinstance(mapping[key], dict) else None
    return doc, f"emptied {label}"


# -- mutations of the text ------------------------------------------------------------------------

_TAGS = [
    "!!python/object/apply:os.system ['true']",
    "!!python/name:os.system",
    "!!binary aGVsbG8=",
    "!!set {a, b}",
    "!!timestamp 2001-12-14t21:59:43.10-05:00",
    "!!omap [a: 1]",
    "!!float 1e999",
    "!!int 0x" + "f" * 400,
    "!!str 5",
    "!!bool yes",
    "!!null ''",
    "!<tag:x> 1",
    "!local 1",
]


def mutate_bytes(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    """Flip, cut or insert bytes; tabs, BOMs, YAML tags, anchors and aliases."""
    kind = rng.choice(
        [
            "flip",
            "cut",
            "insert",
            "invalid utf-8",
            "tab",
            "bom",
            "tag",
            "alias bomb",
            "merge",
            "duplicate line",
            "long line",
            "nul",
            "crlf",
            "anchor",
        ]
    )
    lines = data.split(b"\n")
    at = rng.randrange(len(data) + 1)
    if kind == "flip" and data:
        buf = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
        return bytes(buf), "flipped bytes"
    if kind == "cut":
        return data[:at], f"cut at byte {at}"
    if kind == "insert":
        junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        return data[:at] + junk + data[at:], f"inserted {len(junk)} random bytes at {at}"
    if kind == "invalid utf-8":
        return data[:at] + b"\xff\xfe\xc3" + data[at:], f"invalid UTF-8 at {at}"
    if kind == "tab":
        i = rng.randrange(len(lines))
        lines[i] = b"\t" + lines[i]
        return b"\n".join(lines), f"tab at line {i + 1}"
    if kind == "bom":
        return b"\xef\xbb\xbf" + data, "byte-order mark"
    if kind == "tag":
        tag = rng.choice(_TAGS)
        return data + f"\nextra: {tag}\n".encode() if rng.random() < 0.5 else re.sub(
            rb"(: )([^\n{\[]+)\n", lambda m: m.group(1) + tag.encode() + b"\n", data, count=1
        ), f"tag {tag}"
    if kind == "alias bomb":
        bomb = "a0: &a0 [x, x, x, x, x, x, x, x]\n" + "".join(
            f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}]\n" for i in range(1, 9)
        )
        return data + b"\n" + bomb.encode() + b"parameters: *a8\n", "alias bomb"
    if kind == "merge":
        return b"base: &b {K: 1, target: 2}\n" + data + b"\nmore: {<<: *b, K: 3}\n", "merge key"
    if kind == "duplicate line" and lines:
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
        return b"\n".join(lines), f"duplicated line {i + 1}"
    if kind == "long line":
        return data + b"\ndescription2: " + b"z" * 200_000 + b"\n", "a 200 KB line"
    if kind == "nul":
        return data[:at] + b"\x00" + data[at:], f"NUL at {at}"
    if kind == "crlf":
        return data.replace(b"\n", b"\r\n"), "CRLF line ends"
    return data + b"\nref: &r {a: *r}\n", "alias of itself"


# -- cases ----------------------------------------------------------------------------------------


def _dump(doc: Any) -> bytes:
    try:
        return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True, width=200).encode("utf-8")
    except (yaml.YAMLError, RecursionError, UnicodeEncodeError, ValueError):
        return repr(doc).encode("utf-8", "replace")


def make_case(seed: int, index: int, solve_share: float = 0.1, set_share: float = 0.1) -> Case:
    """The case ``index`` of the fuzz run ``seed``."""
    rng = random.Random(f"{seed}:{index}")
    solve = rng.random() < solve_share
    bases = [p for p in PROBLEMS if p.stem in SOLVE_BASES] if solve else PROBLEMS
    base = rng.choice(bases)
    doc = yaml.safe_load(base.read_text())
    if solve:
        doc.pop("expect", None)
        doc.setdefault("solver", {}).update(SOLVE_BUDGET)
    mutations = []
    raw = None
    for _ in range(rng.choice([1, 1, 1, 2, 2, 3])):
        kind = rng.choices(["value", "perturb", "structure", "bytes"], weights=[3, 3, 2, 1])[0]
        if kind == "bytes":
            raw, what = mutate_bytes(rng, raw if raw is not None else _dump(doc))
        elif raw is None:
            doc, what = {"value": mutate_value, "perturb": perturb, "structure": mutate_structure}[kind](rng, doc)
        else:
            continue  # the document is bytes now
        mutations.append(what)
    data = raw if raw is not None else _dump(doc)
    extra: tuple[str, ...] = ()
    if rng.random() < set_share:
        named = list(doc["parameters"]) if isinstance(doc, dict) and isinstance(doc.get("parameters"), dict) else []
        name = rng.choice(named + ["K", "nope", "", "a" * 5000]) if named or rng.random() < 0.5 else "K"
        value = rng.choice(_TEXTS + _LONG + [str(v) for v in _NUMBERS]).replace("\x00", "")  # argv has no NUL
        extra = ("--set", f"{name}={value}")
        mutations.append(f"--set {_short(name)}={_short(value)}")
    return Case(index, str(base.relative_to(ROOT)), tuple(mutations), "solve" if solve else "simulate", data, extra)


def cases(count: int, seed: int, start: int = 0, **shares) -> Iterator[Case]:
    """Cases ``start`` .. ``start + count - 1`` of the run ``seed``."""
    for index in range(start, start + count):
        yield make_case(seed, index, **shares)


def verdict(code: int | None, err: str, elapsed: float, limit: float) -> str | None:
    """What is wrong with a case's outcome (None: nothing).

    Parameters
    ----------
    code
        Exit code (None: it did not end within the time limit).
    err
        Everything the command wrote to stderr.
    elapsed, limit
        Its wall time and the time allowed (s).
    """
    if code is None or elapsed > limit:
        return f"took more than {limit:g} s"
    if "Traceback" in err:
        return "traceback"
    if "internal error" in err:
        return "internal error"
    if code not in ALLOWED_EXITS:
        return f"exit {code}"
    messages = [line for line in err.splitlines() if not PROGRESS.match(line)]
    if code == 0 and messages:
        return "stderr output on success"
    if code != 0 and len(messages) > 1:
        return f"{len(messages)} lines on stderr"
    if code == 2 and not messages:  # solve reports failures (3, 4) on stdout
        return "no message"
    return None
