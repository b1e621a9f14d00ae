"""The ``launchopt`` command line: ``main(argv) -> exit code``.

Exit codes: 0 success (``solve``: optimal), 2 bad input (one-line message, no traceback),
3 a design target out of reach, 4 a simulation that cannot be completed or a solver failure
(or a design that fails verification), 5 ``check``: a pinned value missed, 1 an internal
error.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sys
import traceback
import warnings
from collections.abc import Sequence
from pathlib import Path

from . import interrupts, models
from .errors import InputError, ProblemError, SimulationError
from .messages import one_line, shorten
from .problem import Problem, load
from .simulate.trajectory import Trajectory
from .units import units_of

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_OUT_OF_REACH, EXIT_FAILED, EXIT_MISSED = 0, 1, 2, 3, 4, 5

#: Exit code of each solution status.
STATUS_EXIT = {"optimal": EXIT_OK, "out_of_reach": EXIT_OUT_OF_REACH, "failed": EXIT_FAILED}


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error instead of usage + exit, and negative numbers as values.

    argparse takes an argument that starts with '-' for an option unless it matches its
    pattern of negative numbers, which before Python 3.13 knows only ``-5`` and ``-.5``:
    ``--range -5e1`` or ``--range -5:10:3`` were "expected one argument". No option of ours
    looks like a number, so anything that starts with '-' and a digit (or '.' and a digit)
    is a value.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")

    def error(self, message: str):
        raise _UsageError(message)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="launchopt", description="Optimal launch design: simulate and optimize throws of "
                                                   "seed-paper mechanisms.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("models", help="list the built-in mechanisms and their presets")
    sim = sub.add_parser("simulate", help="simulate the throw of a problem file")
    sim.add_argument("file", help="problem file (YAML)")
    sim.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a named parameter")
    sim.add_argument("--json", metavar="PATH", help="write the trajectory as JSON (reload with Trajectory.load)")
    sim.add_argument("--plot", metavar="PATH", help="write the trajectory picture (PNG) and phase portraits beside it")
    _animation_options(sim)
    solve = sub.add_parser("solve", help="solve the design block of a problem file (IPOPT), verified by re-simulation")
    solve.add_argument("file", help="problem file (YAML) with a design block")
    solve.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a named parameter")
    solve.add_argument("--solver", action="append", default=[], metavar="KEY=VALUE",
                       help="override a key of the file's solver block (transcription=collocation, steps=600, "
                            "time_limit=none ...)")
    solve.add_argument("--json", metavar="PATH", help="write the solution as JSON (reload with Solution.load)")
    solve.add_argument("--plot", metavar="PATH", help="write the optimal throw's picture (PNG)")
    _animation_options(solve)
    from .studycli import add_parsers

    add_parsers(sub, _output_path)
    check = sub.add_parser("check", help="solve problem files and compare with their expect blocks")
    check.add_argument(
        "paths", nargs="*", default=["problems"], help="problem files or directories (default: problems)"
    )
    return parser


def _animation_options(parser) -> None:
    parser.add_argument("--animate", metavar="PATH", help="write an animation of the throw (.gif; .mp4 with ffmpeg)")
    parser.add_argument("--slow", type=float, metavar="F", help="the animation F times slower than real time")


def _animation_path(args) -> Path | None:
    """``--animate``'s file, checked before any work (``--slow`` only with it)."""
    if args.animate is None:
        if args.slow is not None:
            raise ProblemError("--slow: goes with --animate PATH")
        return None
    from .plots.animation import check_animation_path  # matplotlib only when an animation is asked for

    if args.slow is not None and not (math.isfinite(args.slow) and args.slow > 0):
        raise ProblemError(f"--slow {args.slow:g}: expected a positive factor (1 is real time, 4 four times slower)")
    return check_animation_path(args.animate)


def _animate(args, path: Path | None, traj: Trajectory, problem: Problem) -> list[Path]:
    """Write ``--animate``'s file of ``traj`` (nothing without it)."""
    if path is None or traj is None:
        return []
    from .plots.animation import save_animation

    u = units_of(problem)
    return _write(
        "--animate",
        path,
        lambda p: [save_animation(traj, p, slow=args.slow or 1.0, units=u.axis("x"), time_unit=u.of("t")).path],
    )


def parse_sets(items: Sequence[str]) -> dict[str, str]:
    """``["K=5", "h=2*3"]`` -> ``{"K": "5", "h": "2*3"}``."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise ProblemError(f"--set {shorten(item)!r}: expected NAME=VALUE, e.g. --set K=5")
        out[name.strip()] = value.strip()
    return out


def parse_solver(items: Sequence[str], problem: Problem) -> dict:
    """``["transcription=collocation", "steps=600"]`` -> the solver options they change,
    each value read as its key's type and the options checked together."""
    import dataclasses

    from .optimize.spec import SolverOptions

    fields = [f.name for f in dataclasses.fields(SolverOptions)]
    out: dict = {}
    for item in items:
        key, sep, text = (part.strip() for part in item.partition("="))
        if not sep or not key or not text:
            raise ProblemError(f"--solver {shorten(item)!r}: expected KEY=VALUE, "
                               "e.g. --solver transcription=collocation")
        if key not in fields:
            raise ProblemError(f"--solver {shorten(key)}: no such solver key; keys: {', '.join(fields)}")
        default = getattr(SolverOptions(), key)
        kind = ("true or false" if isinstance(default, bool) else "an integer" if isinstance(default, int)
                else "a number of seconds or none" if key == "time_limit" else "a number")
        try:
            if key == "time_limit" and text.lower() in ("none", "null"):
                value = None
            elif isinstance(default, bool):
                if text.lower() not in ("true", "false", "yes", "no", "1", "0"):
                    raise ValueError(text)
                value = text.lower() in ("true", "yes", "1")
            elif isinstance(default, int):
                value = int(text)
            elif isinstance(default, float) or key == "time_limit":
                value = float(text)
            else:
                value = text
        except ValueError:
            raise ProblemError(f"--solver {key}: expected {kind}, got {shorten(text)!r}") from None
        out[key] = value
    try:
        problem.solver_options.changed(**out)
    except (TypeError, ValueError) as err:
        raise ProblemError(f"--solver: {err}") from None
    return out


def _models_text() -> str:
    lines = []
    aliases = {v: k for k, v in models.aliases().items()}
    for name in models.names():
        model = models.get(name)
        alias = f" ({aliases[name]})" if name in aliases else ""
        lines.append(f"{name}{alias}: {model.title} [{model.section}], a {model.kind}")
        mech = model.mechanism
        lines.append(f"    coordinates: {', '.join(mech.coordinates)}")
        lines.append("    parameters:  " + ", ".join(f"{k} = {v:g}" for k, v in model.defaults.items()))
        lines.append(
            "    initial:     "
            + ", ".join(
                f"{k} = {v:.6g}" if isinstance(v, (int, float)) else f"{k} = {v.text}" for k, v in model.initial.items()
            )
        )
        if model.kind == "trebuchet":
            lines.append(
                f"    phases:      {', '.join(model.phase_names())}; released by "
                f"{'its velocity angle (release_angle)' if model.release == 'angle' else 'time (t_release)'}"
            )
        if model.pulses:
            lines.append(
                f"    pulses:      paper {', '.join(model.pulses.paper)}; impulse {', '.join(model.pulses.impulse)}"
            )
        for preset_name, preset in model.presets.items():
            lines.append(f"    preset {preset_name}: {preset.description}")
    return "\n".join(lines)


#: Relative energy drift of a drag-free phase above which the summary warns.
DRIFT_WARNING = 1e-6


def _energy_note(traj: Trajectory) -> tuple[str, float]:
    """Energy summary of each phase, and the worst drift of the drag-free ones, relative to the
    largest kinetic energy (so that it does not depend on where the potential's zero is)."""
    notes, worst = [], 0.0
    drag = traj.drag.get("law") != "none" and bool(traj.drag.get("K", 0) or "Cd" in traj.drag)
    for phase in traj.phases:
        e0 = phase.energy[0]
        scale = max(float(phase.kinetic.max()), 1e-300)
        if drag and phase.name == "flight":
            notes.append(f"{phase.name} {100 * (phase.energy[-1] - e0) / scale:+.3g} % of its kinetic energy (drag)")
        else:
            drift = float(abs(phase.energy - e0).max() / scale)
            worst = max(worst, drift)
            notes.append(f"{phase.name} drift {drift:.2g}")
    return "; ".join(notes), worst


def drag_text(drag: dict, split: bool = False) -> str:
    """A trajectory's drag in one phrase."""
    if drag.get("law") == "none":
        return "none"
    if "Cd" in drag:
        values = ", ".join(
            f"{k} {drag[k]:g}" if isinstance(drag[k], float) else f"{k} {drag[k]}"
            for k in ("Cd", "density", "diameter", "area", "viscosity")
            if k in drag
        )
        text = f"quadratic from {values}"
    else:
        text = f"{drag['law']} K = {drag['K']:g}"
    if drag.get("wind"):
        text += f", wind {drag['wind']:g}"
    return text + (f" (split by {drag['split']})" if split else "")


def summary_text(problem: Problem, traj: Trajectory) -> str:
    """The human-readable result of ``launchopt simulate``."""
    model = problem.model
    opts = problem.integrator
    u = units_of(problem)
    m, s, v, n = u.suffix("x"), u.suffix("t"), u.suffix("speed"), u.suffix("force")
    method = f"cvodes rtol {opts.rtol:g} atol {opts.atol:g}" if opts.method == "cvodes" else f"rk4 step {opts.step:g}"
    lines = [f"{problem.name}: {model.title} [{model.section}]"]
    if problem.description:
        lines.append(f"  {problem.description}")
    lines += [
        f"  units             {u.title}",
        f"  integrator        {method}",
        f"  drag              {drag_text(traj.drag, model.kind == 'body')}{u.suffix('K') if 'K' in traj.drag else ''}",
    ]
    if len(traj.events) > 1:
        lines.append("  events            " + ", ".join(f"{k} t = {v:.10g}{s}" for k, v in traj.events.items()))
    if traj.release:
        r = traj.release
        lines.append(
            f"  release           t = {r.t:.6g}{s} at ({r.x:.6g}, {r.y:.6g}){m}, velocity ({r.vx:.6g}, {r.vy:.6g}){v}"
        )
    for phase in traj.phases:
        for name, values in phase.forces.items():
            if values.size:
                lines.append(
                    f"  {name:<17} {phase.name}: from {values[0]:.6g} to {values[-1]:.6g}, "
                    f"least {values.min():.6g}, most {values.max():.6g}{n}"
                )
    lines += [
        f"  departure         speed {traj.departure_speed:.8g}{v}, angle {math.degrees(traj.departure_angle):.6g} deg",
        f"  range             {traj.range:.10g}{m}" + ("   (thrown backwards: towards -x)" if traj.range < 0 else ""),
        f"  flight_time       {traj.flight_time:.10g}{s}",
        f"  revolutions       {traj.revolutions:.10g}",
        f"  landing           t = {traj.landing.t:.10g}{s} at x = {traj.landing.x:.10g}{m}, "
        f"y = {traj.landing.y:.10g}{m}",
        f"  impact speed      {traj.impact_speed:.8g}{v}"
        + (f", spin rate {traj.spin_rate:.8g}{u.suffix('spin_rate')}" if model.spin else ""),
        f"  max height        {traj.max_height:.8g}{m} (ground {traj.ground:.6g}{m})",
    ]
    note, drift = _energy_note(traj)
    lines.append(f"  energy            {note}")
    if drift > DRIFT_WARNING:
        lines.append(
            f"  warning: the energy drifts by {drift:.2g} without drag: the integration is inaccurate "
            "(tighten solver.rtol / atol or reduce solver.step)"
        )
    for warning in traj.warnings:
        lines.append(f"  warning: {warning}")
    return "\n".join(lines)


def _output_path(option: str, value: str | None, suffixes: tuple[str, ...]) -> Path | None:
    """Check an output path before any work is done (ProblemError when unusable)."""
    if value is None:
        return None
    path = Path(value)
    if path.suffix.lower() not in suffixes:
        raise ProblemError(f"{option} {shorten(value)}: expected a file name ending in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ProblemError(f"{option} {shorten(value)}: is a directory")
    return path


def _write(option: str, path: Path, write) -> list[Path]:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return write(path)
    except OSError as err:
        raise ProblemError(f"{option} {path}: cannot write ({err.strerror or err})") from None


def _save_json(traj: Trajectory, path: Path, problem: Problem | None = None) -> list[Path]:
    data = traj.to_dict()
    if problem is not None:
        data["units"] = units_of(problem).describe()
    path.write_text(json.dumps(data, indent=1))
    return [path]


def save_solution(sol, path: Path, problem: Problem) -> list[Path]:
    """A solution's JSON with the units of its fields (``Solution.load`` reads it back)."""
    path.write_text(json.dumps({**sol.to_dict(), "units": units_of(problem).describe()}, indent=1))
    return [path]


def _simulate(args) -> int:
    json_path = _output_path("--json", args.json, (".json",))
    plot_path = _output_path("--plot", args.plot, (".png",))
    animation = _animation_path(args)
    problem = load(args.file, parse_sets(args.set), "--set")
    traj = problem.simulate()
    written = _write("--json", json_path, lambda p: _save_json(traj, p, problem)) if json_path else []
    if plot_path:
        from .plots import save_throw_plots  # matplotlib only when a picture is asked for

        written += _write("--plot", plot_path, lambda p: save_throw_plots(traj, p, units_of(problem)))
    written += _animate(args, animation, traj, problem)
    print(summary_text(problem, traj))  # after the files: a closed pipe (| head) loses nothing
    for path in written:
        print(f"  wrote {path}")
    return EXIT_OK


def solution_text(problem: Problem, sol) -> str:
    """The human-readable result of ``launchopt solve``."""
    model = problem.model
    lines = [f"{problem.name}: {model.title} [{model.section}]"]
    if problem.description:
        lines.append(f"  {problem.description.strip()}")
    starts = f", {sol.starts} NLP solves" if sol.starts > 1 else ""
    u = units_of(problem)
    lines += [
        f"  status            {sol.status}: {sol.message}",
        f"  NLP solver        {sol.ipopt_status}, {sol.iterations} iterations{starts}",
        f"  transcription     {sol.transcription}",
        f"  units             {u.title}",
    ]
    if sol.status == "optimal":
        lines.append(
            f"  objective         {problem.design.sense} {problem.design.objective.text} = "
            f"{sol.objective:.10g}{u.suffix('objective')}"
        )
    lb, ub, _ = problem.variable_bounds({**problem.named_values(), **(sol.parameters or {})})
    for i, (name, value) in enumerate(sol.variables.items()):
        label = "variables" if i == 0 else ""
        at = (
            " (at lower bound)"
            if abs(value - lb[i]) <= 1e-7 * max(1, abs(lb[i]))
            else " (at upper bound)"
            if abs(value - ub[i]) <= 1e-7 * max(1, abs(ub[i]))
            else ""
        )
        lines.append(f"  {label:<17} {name} = {value:.10g}{u.suffix(name)}   in [{lb[i]:g}, {ub[i]:g}]{at}")
    for i, c in enumerate(sol.constraints):
        label = "constraints" if i == 0 else ""
        state = "active" if c.active else "inactive"
        unit = u.suffix(c.text.split()[0]) if c.text.split() else ""
        lines.append(f"  {label:<17} {c.text:<28} {c.lhs:.10g} {c.op} {c.rhs:.10g}{unit}   {state}")
    q = sol.quantities
    if q:
        shown = [
            "range",
            "flight_time",
            "revolutions",
            "lift_off_time",
            "release_time",
            "release_speed",
            "release_angle",
            "impact_speed",
            "max_height",
            "min_sling_tension",
        ]
        text = ", ".join(
            f"{k} {q[k]:.8g}{u.suffix(k)}"
            for k in shown
            if k in q
            and (k != "revolutions" or model.spin)
            and (k not in ("release_time", "release_angle") or model.kind == "trebuchet")
        )
        source = "CVODES re-simulation" if sol.resimulated else "the NLP's values, not re-simulated"
        lines.append(f"  quantities        {text}   ({source})")
    if sol.verification:
        worst = ", ".join(f"{k} {v:.2g}" for k, v in sol.verification.items())
        lines.append(f"  verification      |NLP - CVODES rtol 1e-12|: {worst}")
    from .sensitivities import solution_lines  # scenarios and sensitivities

    lines += solution_lines(problem, sol)
    lines.append(
        f"  time              setup {sol.setup_time:.3f} s, solve {sol.solve_time:.3f} s "
        f"(NLP solvers {sol.ipopt_time:.3f} s; the rest: scan, guesses, verification)"
    )
    return "\n".join(lines)


def _solve(args) -> int:
    json_path = _output_path("--json", args.json, (".json",))
    plot_path = _output_path("--plot", args.plot, (".png",))
    animation = _animation_path(args)
    problem = load(args.file, parse_sets(args.set), "--set")
    if problem.design is None:
        raise ProblemError(f"{args.file}: has no design block: nothing to solve (use 'launchopt simulate')")
    options = parse_solver(args.solver, problem)
    print(f"{problem.name}: solving ...", file=sys.stderr, flush=True)
    sol = problem.solve(**options)
    written = _write("--json", json_path, lambda p: save_solution(sol, p, problem)) if json_path else []
    if plot_path and sol.trajectory is not None:
        from .plots import save_throw_plots

        written += _write("--plot", plot_path, lambda p: save_throw_plots(sol.trajectory, p, units_of(problem)))
    written += _animate(args, animation, sol.trajectory, problem)
    args.exit_code = STATUS_EXIT[sol.status]  # kept if the reader of the output goes away
    print(solution_text(problem, sol))  # after the files: a closed pipe (| head) loses nothing
    for path in written:
        print(f"  wrote {path}")
    return STATUS_EXIT[sol.status]


def _check(args) -> int:
    from .checking import CheckRow, check_file, problem_files, table

    files = problem_files(args.paths)
    if not files:
        raise ProblemError(f"no problem file with an expect block under {' '.join(args.paths)}")
    rows, codes = [], []
    for i, path in enumerate(files, 1):
        print(f"[{i}/{len(files)}] {path} ...", file=sys.stderr, flush=True)
        try:
            result = check_file(path)
        except InputError as err:
            _error(f"launchopt: error: {err}")
            rows.append(CheckRow(Path(path).stem, "input", "valid", "error", "-", False))
            codes.append(EXIT_INPUT)
            continue
        rows.extend(result.rows)
        if not result.ok:
            bad = [r.found for r in result.rows if r.name == "status" and not r.ok]
            codes.append(STATUS_EXIT.get(bad[0], EXIT_FAILED) if bad and bad[0] != "optimal" else EXIT_MISSED)
    args.exit_code = next(
        (c for c in (EXIT_INPUT, EXIT_FAILED, EXIT_OUT_OF_REACH, EXIT_MISSED) if c in codes), EXIT_OK
    )  # kept if the reader of the output goes away
    print(table(rows))
    missed = sum(not r.ok for r in rows)
    print(f"{len(files)} problems, {len(rows)} values, {missed} missed")
    return args.exit_code


def _run(args) -> int:
    """Run the parsed command; returns its exit code."""
    if args.command == "models":
        print(_models_text())
        return EXIT_OK
    if args.command == "solve":
        return _solve(args)
    if args.command == "check":
        return _check(args)
    if args.command in ("sweep", "table", "aim", "battery", "dispersion"):
        from . import studycli

        if args.command == "battery":
            return studycli.run_battery_command(args, _output_path, parse_sets, STATUS_EXIT)
        if args.command == "dispersion":
            return studycli.run_dispersion_command(args, _output_path, parse_sets, STATUS_EXIT)
        if args.command == "sweep":
            return studycli.run_sweep_command(args, _output_path, parse_sets)
        if args.command == "table":
            return studycli.run_table_command(args, _output_path, parse_sets)
        return studycli.run_aim_command(args, _output_path, parse_sets, solution_text, STATUS_EXIT)
    return _simulate(args)


#: How CasADi's SUNDIALS interface starts the report of a callback that raised ('rhs failed: ').
_CALLBACK_FAILED = re.compile(r"[a-zA-Z]\w{0,20} failed: ")

#: The inputs CasADi prints of a numeric call that failed (a nested integrator cut short by a
#: Ctrl-C, say): a head line, then one line per input, a matrix's rows on lines of their own.
_DUMP_HEAD = re.compile(r"Function \S+ \(0x[0-9a-fA-F]+\)")
_DUMP_LINE = re.compile(r"Input \d+ \(.*\): |\s*\[|\s*$|NULL$")


class _QuietStderr:
    """``sys.stderr`` while a command runs: CasADi's warnings, which its C++ core prints through
    ``sys.stderr`` in pieces (``CasADi - <time> WARNING("...") [file.cpp:line]``), are kept in
    :attr:`warnings` instead of shown, and so are the inputs it prints of a call that failed
    (launchopt reports the failure itself, or retries); everything else passes at once."""

    def __init__(self, stream):
        self.stream = stream
        self.pending: list[str] | None = None
        self.dump: list[str] | None = None  # the unfinished line of an input dump being held back
        self.warnings: list[str] = []

    def write(self, text: str) -> int:
        if self.dump is not None:
            return self._dumped(text)
        if self.pending is None:
            if text and ("Function ".startswith(text) or text.startswith("Function ")):
                self.dump = []
                return self._dumped(text)
            if not text.startswith("CasADi - ") and not _CALLBACK_FAILED.match(text):
                return self.stream.write(text)
            self.pending = []
        self.pending.append(text)
        block = "".join(self.pending)
        if _CALLBACK_FAILED.match(block):  # 'rhs failed: ' 'KeyboardInterrupt' '\n' from CVODES' callbacks
            if block.endswith("\n") or len(block) > 100_000:
                self.pending = None
                if "KeyboardInterrupt" not in block:  # an interrupt is reported as one, below
                    self.stream.write(block)
            return len(text)
        if block.endswith("]\n") or len(block) > 100_000:  # CasADi ends a message with its source location
            self.pending = None
            if ' WARNING("' in block:
                self.warnings.append(block.split(' WARNING("', 1)[1])
            else:
                self.stream.write(block)
        return len(text)

    def _dumped(self, text: str) -> int:
        """Hold back an input dump, line by line: the first line that is not one of its own
        ends it and is written as any other text."""
        self.dump.append(text)
        block = "".join(self.dump)
        head, newline, rest = block.partition("\n")
        if not newline:  # the head line is still being written
            if not "Function ".startswith(head[:9]):
                self.dump = None
                self.stream.write(block)
            return len(text)
        if not _DUMP_HEAD.fullmatch(head):  # not a dump after all
            self.dump = None
            self.stream.write(block)
            return len(text)
        lines = rest.split("\n")
        for k, line in enumerate(lines[:-1]):
            if not _DUMP_LINE.match(line):  # the dump ended before this line
                self.dump = None
                self.warnings.append(f"the inputs of a failed call of {head.split()[1]}")
                self.write("\n".join(lines[k:]))
                return len(text)
        self.dump = [head + "\n", lines[-1]]  # its complete lines dropped, the head kept
        return len(text)

    def close_block(self) -> None:
        """Show what was held back of a message that never ended (not an input dump's end)."""
        if self.pending:
            self.stream.write("".join(self.pending))
        if self.dump is not None and "\n" in "".join(self.dump):
            self.warnings.append(f"the inputs of a failed call of {self.dump[0].split()[1]}")
        elif self.dump:
            self.stream.write("".join(self.dump))
        self.pending = self.dump = None

    def __getattr__(self, name):  # flush, fileno, isatty, encoding, ... of the real stream
        return getattr(self.stream, name)


def _warnings_note(caught, casadi: list[str]) -> str:
    """One line: how many warnings were hidden, and the first few of them."""
    kinds: list[str] = []
    for w in caught:
        text = f"{w.category.__name__}: {str(w.message).splitlines()[0] if str(w.message) else ''}"
        if text not in kinds:
            kinds.append(text)
    for text in casadi:
        text = f"CasADi: {text.splitlines()[0]}"
        if text not in kinds:
            kinds.append(text)
    count = len(caught) + len(casadi)
    return one_line(
        f"launchopt: note: {count} warning{'s' * (count != 1)} hidden: "
        + "; ".join(shorten(k) for k in kinds[:3])
        + ("; ..." if len(kinds) > 3 else "")
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    Python warnings (numpy's overflow RuntimeWarnings, say) and CasADi's warnings are not
    shown; with ``--debug`` one line at the end says how many there were. Warnings that the
    interpreter turns into errors (``-W error``) stay errors.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    quiet = _QuietStderr(sys.stderr)
    sys.stderr = quiet
    try:
        with warnings.catch_warnings(record=True) as caught, interrupts.noted():
            code = _main(argv, debug)
    finally:
        quiet.close_block()
        if sys.stderr is quiet:
            sys.stderr = quiet.stream
    if debug and (caught or quiet.warnings):
        print(_warnings_note(caught, quiet.warnings), file=sys.stderr)
    return code


def _interrupted() -> int:
    print("launchopt: interrupted", file=sys.stderr)
    return 130


def _error(text: str) -> None:
    """One line on stderr (long echoed values cut, see :func:`launchopt.messages.one_line`)."""
    print(one_line(text), file=sys.stderr)


def _main(argv: list[str], debug: bool) -> int:
    args = None
    noted_before = interrupts.count()
    try:
        args = _parser().parse_args(argv)
        code = _run(args)
        sys.stdout.flush()  # here, not at exit: a reader that went away is handled below
        if code != 130:  # (a study reports its own interrupt)
            interrupts.check()  # a Ctrl-C that CasADi swallowed: the command was cut short
        return code
    except _UsageError as err:
        _error(f"launchopt: error: {err} (see launchopt --help)")
        return EXIT_INPUT
    except InputError as err:
        _error(f"launchopt: error: {err}")
        return EXIT_INPUT
    except SimulationError as err:
        if interrupts.count() > noted_before:  # CasADi turned a Ctrl-C into a failure
            return _interrupted()
        _error(f"launchopt: simulation failed: {err}")
        return EXIT_FAILED
    except KeyboardInterrupt:
        return _interrupted()
    except BrokenPipeError:  # the reader went away (| head): the files are written, stay quiet
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return getattr(args, "exit_code", EXIT_OK)
    except Exception as err:  # noqa: BLE001 - the last line of defence: one line, no traceback
        if interrupts.count() > noted_before and not debug:  # a Ctrl-C inside CasADi may come out as any error
            return _interrupted()
        if debug:
            traceback.print_exc()
        _error(f"launchopt: internal error: {type(err).__name__}: {err} (run with --debug for details)")
        return EXIT_INTERNAL


def entry() -> None:
    """Console-script entry point. Once the command is done, a Ctrl-C is ignored: it would
    only cut the interpreter's clean-up short (at its end Python resets SIGINT to its
    default, and the process would die of the signal after its work was written)."""
    code = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)
