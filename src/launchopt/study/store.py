"""The results store of a study: one SQLite file, one row per finished case.

A row is written in one transaction as soon as its case is solved (WAL journal), so a study
killed at any moment, even by SIGKILL, keeps every finished case and no half-written row;
``synchronous=NORMAL`` is safe against a killed process (only a power cut can lose the last
commits). The store remembers what it is a study *of*: the problem file's content hash, the
named parameters set differently from the file's, the solver options and the grid. Opening it
for anything else is refused, so results of different studies are never mixed; re-opening it
for the same study resumes it.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import sqlite3
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..messages import shorten
from ..yamlfile import ProblemError

#: Columns every store has, besides one per swept parameter and one per design variable.
FIXED_COLUMNS = ("case", "status", "objective", "iterations", "wall_time", "deviation", "warm_from", "message",
                 "quantities", "warm", "worker")

#: Quantities written to CSV exports after the design variables.
CSV_QUANTITIES = ("range", "flight_time", "revolutions", "release_time", "release_speed", "impact_speed", "max_height")

SCHEMA_VERSION = "1"


@dataclass(frozen=True)
class StudyIdentity:
    """What a store holds results of."""

    kind: str
    problem: str
    problem_hash: str
    overrides: Mapping[str, str]
    grid: Mapping[str, list[float]]
    parameters: tuple[str, ...]
    variables: tuple[str, ...]
    source: str = ""
    objective: str = ""
    solver: str = ""

    def as_meta(self) -> dict[str, str]:
        return {
            "schema": SCHEMA_VERSION,
            "kind": self.kind,
            "problem": self.problem,
            "problem_hash": self.problem_hash,
            "overrides": json.dumps(dict(self.overrides), sort_keys=True),
            "grid": json.dumps(dict(self.grid)),
            "parameters": json.dumps(list(self.parameters)),
            "variables": json.dumps(list(self.variables)),
            "source": self.source,
            "objective": self.objective,
            "solver": self.solver,
        }


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _num(value: Any) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


class Store:
    """An open results store (see the module docstring).

    Parameters
    ----------
    path
        The SQLite file (created when missing).
    identity
        The study it must hold; a store of another study is refused (ProblemError).
    """

    def __init__(self, path: str | Path, identity: StudyIdentity, option: str = "--store"):
        self.path = Path(path)
        self.identity = identity
        self.option = option
        for name in (*identity.parameters, *identity.variables):
            if name in FIXED_COLUMNS:
                raise ProblemError(f"{name!r} cannot be stored: the results store has a column of that name")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(str(self.path), timeout=60, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        except (sqlite3.Error, OSError) as err:
            raise ProblemError(f"{self.option} {self.path}: cannot open the results store ({_reason(err)})") from None
        if "meta" in tables:
            try:
                self._check_identity()
            except sqlite3.Error as err:
                self._db.close()
                raise ProblemError(f"{self.option} {self.path}: not a launchopt results store ({_reason(err)})") \
                    from None
            if "cases" not in tables:
                self._db.close()
                raise ProblemError(f"{self.option} {self.path}: a damaged results store (it has no table of cases)")
        elif tables:
            raise ProblemError(f"{self.option} {self.path}: is an SQLite file but not a launchopt results store")
        else:
            try:
                self._create()
            except sqlite3.Error as err:
                raise ProblemError(f"{self.option} {self.path}: cannot create the results store ({_reason(err)})") \
                    from None

    # -- set-up ----------------------------------------------------------------------------

    def _create(self) -> None:
        ident = self.identity
        columns = ['"case" INTEGER PRIMARY KEY']
        columns += [f"{_quote(n)} REAL NOT NULL" for n in ident.parameters]
        columns += ["status TEXT NOT NULL", "objective REAL"]
        columns += [f"{_quote(n)} REAL" for n in ident.variables]
        columns += ["iterations INTEGER", "wall_time REAL", "deviation REAL", "warm_from TEXT", "message TEXT",
                    "quantities TEXT", "warm TEXT", "worker TEXT"]
        meta = ident.as_meta() | {"created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}  # with the file's text
        with self._db:
            self._db.execute("BEGIN")
            self._db.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            self._db.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
            self._db.execute(f"CREATE TABLE cases ({', '.join(columns)})")

    def _check_identity(self) -> None:
        meta = dict(self._db.execute("SELECT key, value FROM meta"))  # SQLite's errors: not a store of ours
        mine = self.identity.as_meta()
        where = f"{self.option} {self.path}"
        if meta.get("schema") != SCHEMA_VERSION:
            raise ProblemError(f"{where}: written by another version of launchopt (schema {meta.get('schema')}); "
                               "use a new store")
        if meta.get("kind") != mine["kind"]:
            raise ProblemError(f"{where}: holds a {meta.get('kind')}, not a {mine['kind']}; use another --store path")
        if meta.get("problem_hash") != mine["problem_hash"]:
            raise ProblemError(
                f"{where}: holds results of a different problem ({meta.get('problem')}, content hash "
                f"{meta.get('problem_hash', '?')[:12]}; this one is {mine['problem_hash'][:12]}): the file has changed "
                "since, or it is another file. Results are never mixed: use another --store path or delete this one")
        if meta.get("overrides") != mine["overrides"]:
            raise ProblemError(f"{where}: was made with the named parameters {meta.get('overrides')} set, not "
                               f"{mine['overrides']} (--set); use another --store path")
        if meta.get("solver", "") != mine["solver"]:
            raise ProblemError(f"{where}: was made with other solver options ({meta.get('solver')}); use another "
                               "--store path")
        if meta.get("grid") != mine["grid"]:
            what = ("a firing table over other ranges", "--range") if mine["kind"] == "table" else \
                ("a sweep over another grid", "--grid")
            raise ProblemError(f"{where}: holds {what[0]} ({_grid_text(meta.get('grid'))}); use another --store "
                               f"path or the same {what[1]}")

    @contextlib.contextmanager
    def _damage(self):
        """SQLite's errors (a file with random bytes in it, a table dropped, ...) as one line."""
        try:
            yield
        except sqlite3.Error as err:
            raise ProblemError(f"{self.option} {self.path}: a damaged results store ({_reason(err)})") from None

    def meta(self) -> dict[str, str]:
        """The store's description (problem, hash, overrides, grid, ...)."""
        with self._damage():
            return dict(self._db.execute("SELECT key, value FROM meta"))

    def set_meta(self, key: str, value: str) -> None:
        """Add or replace one entry of the description (e.g. a firing table's limits)."""
        with self._damage(), self._db:
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- rows ------------------------------------------------------------------------------

    def finished(self) -> set[int]:
        """Numbers of the cases already stored."""
        with self._damage():
            return {r[0] for r in self._db.execute('SELECT "case" FROM cases')}

    def forget_errors(self) -> int:
        """Delete the rows of cases that raised (an interrupted solver, a crashed worker): a
        resumed study solves them again. Returns how many there were."""
        with self._damage(), self._db:
            return self._db.execute("DELETE FROM cases WHERE status = 'error'").rowcount

    def count(self) -> int:
        """How many cases are stored."""
        with self._damage():
            return self._db.execute("SELECT count(*) FROM cases").fetchone()[0]

    def statuses(self) -> dict[int, str]:
        """Case number -> status of every stored case."""
        with self._damage():
            return dict(self._db.execute('SELECT "case", status FROM cases'))

    def add(self, row: Mapping[str, Any]) -> bool:
        """Write one finished case in its own transaction; False when it was stored already."""
        ident = self.identity
        values = [int(row["case"])]
        values += [float(row["parameters"][n]) for n in ident.parameters]
        values += [row["status"], _num(row.get("objective"))]
        values += [_num(row["variables"].get(n)) for n in ident.variables]
        values += [int(row.get("iterations", 0)), float(row.get("wall_time", 0.0)), _num(row.get("deviation")),
                   row.get("warm_from", ""), row.get("message", ""),
                   json.dumps({k: _num(v) for k, v in row.get("quantities", {}).items()}),
                   json.dumps(row.get("warm") or {}), row.get("worker", "")]
        marks = ", ".join("?" * len(values))
        with self._damage(), self._db:
            cursor = self._db.execute(f"INSERT OR IGNORE INTO cases VALUES ({marks})", values)
        return cursor.rowcount == 1

    def rows(self) -> list[dict[str, Any]]:
        """Every stored case, by number, as dictionaries like the ones :meth:`add` takes."""
        return self._select('SELECT * FROM cases ORDER BY "case"')

    def row(self, case: int) -> dict[str, Any] | None:
        """One stored case, or None."""
        found = self._select('SELECT * FROM cases WHERE "case" = ?', (int(case),))
        return found[0] if found else None

    def _select(self, query: str, args: tuple = ()) -> list[dict[str, Any]]:
        try:
            return self._decode(self._db.execute(query, args))
        except (sqlite3.Error, KeyError, ValueError, TypeError) as err:
            raise ProblemError(f"{self.option} {self.path}: a damaged results store ({_reason(err)})") from None

    def _decode(self, cursor) -> list[dict[str, Any]]:
        ident = self.identity
        names = [d[0] for d in cursor.description]
        out = []
        for record in cursor:
            r = dict(zip(names, record))
            out.append({
                "case": r["case"],
                "parameters": {n: r[n] for n in ident.parameters},
                "status": r["status"],
                "objective": _float(r["objective"]),
                "variables": {n: _float(r[n]) for n in ident.variables},
                "iterations": r["iterations"],
                "wall_time": r["wall_time"],
                "deviation": _float(r["deviation"]),
                "warm_from": r["warm_from"],
                "message": r["message"],
                "quantities": {k: _float(v) for k, v in json.loads(r["quantities"] or "{}").items()},
                "warm": json.loads(r["warm"] or "{}"),
                "worker": r["worker"],
            })
        return out

    def export_csv(self, path: str | Path) -> Path:
        """Write every stored case as CSV: case, one column per swept parameter, status,
        objective, one per design variable, then quantities, iterations, wall time,
        verification deviation, warm start and message."""
        path = Path(path)
        ident = self.identity
        rows = self.rows()
        header = ["case", *ident.parameters, "status", "objective", *ident.variables, *CSV_QUANTITIES,
                  "iterations", "wall_time", "deviation", "warm_from", "message"]
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("w", newline="") as f:
                out = csv.writer(f)
                out.writerow(header)
                for r in rows:
                    out.writerow([r["case"], *(repr(float(r["parameters"][n])) for n in ident.parameters), r["status"],
                                  _cell(r["objective"]), *(_cell(r["variables"][n]) for n in ident.variables),
                                  *(_cell(r["quantities"].get(q)) for q in CSV_QUANTITIES),
                                  r["iterations"], f"{r['wall_time']:.6f}", _cell(r["deviation"]), r["warm_from"],
                                  r["message"]])
        except OSError as err:
            raise ProblemError(f"--csv {path}: cannot write ({err.strerror or err})") from None
        return path


def _reason(err: BaseException) -> str:
    """An error of SQLite (or of decoding a row) on one short line."""
    return f"{type(err).__name__}: {shorten(' '.join(str(err).split()))}"


def _float(value) -> float:
    return math.nan if value is None else float(value)


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return repr(float(value))


def _grid_text(grid_json: str | None) -> str:
    try:
        grid = json.loads(grid_json or "{}")
        return ", ".join(f"{k}: {len(v)} values {v[0]:g}..{v[-1]:g}" for k, v in grid.items())
    except (ValueError, TypeError, IndexError):
        return "?"


def open_store(path: str | Path, option: str = "--store") -> Store:
    """Open an existing store, whatever study it holds (for plots, tables and exports)."""
    path = Path(path)
    if not path.is_file():
        raise ProblemError(f"{option} {path}: no such results store")
    try:
        db = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True)
        meta = dict(db.execute("SELECT key, value FROM meta"))
        db.close()
        identity = StudyIdentity(meta["kind"], meta["problem"], meta["problem_hash"], json.loads(meta["overrides"]),
                                 json.loads(meta["grid"]), tuple(json.loads(meta["parameters"])),
                                 tuple(json.loads(meta["variables"])), meta.get("source", ""),
                                 meta.get("objective", ""), meta.get("solver", ""))
    except (sqlite3.Error, KeyError, ValueError) as err:
        raise ProblemError(f"{option} {path}: not a launchopt results store ({_reason(err)})") from None
    return Store(path, identity, option)


def read_store(path: str | Path, option: str = "--store") -> tuple[dict[str, str], list[dict[str, Any]]]:
    """(meta, rows) of an existing store."""
    with open_store(path, option) as store:
        return store.meta(), store.rows()
