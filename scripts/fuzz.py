"""Fuzz the command line with mutated problem files, each in its own process with a timeout.

    python scripts/fuzz.py [--cases 2000] [--seed 1] [--jobs 2] [--timeout 60] [--out out/fuzz]
                           [--start 0] [--solve-share 0.1]

Cases are built by ``tests/fuzzcases.py`` from the shipped ``problems/`` (the in-suite
``tests/test_fuzz.py`` runs a few hundred of them in-process). Each runs as
``python -m launchopt simulate|solve FILE [--set ...]``; it must end in exit 0, 2, 3 or 4
within the timeout, with one line on stderr when it fails and never a traceback or an
internal error. The counts of outcomes are printed at the end; every bad case is written to
``--out`` as ``<case>.yaml`` (the file) and ``<case>.txt`` (the command, the mutations, the
exit code, the time and stderr), and ``summary.txt`` holds the counts. Exit 0 when no case
was bad, else 1. Rebuild one case with ``--start N --cases 1``.
"""

from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fuzzcases import Case, cases, verdict  # noqa: E402


def run_case(case: Case, timeout: float, workdir: Path) -> dict:
    """Run one case in a subprocess; its outcome."""
    path = workdir / case.name
    path.write_bytes(case.data)
    env = dict(os.environ, PYTHONWARNINGS="default")  # warnings must not reach stderr anyway
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", "launchopt", *case.argv(path)], capture_output=True,
                              timeout=timeout, cwd=workdir, env=env)
        code, err = proc.returncode, proc.stderr.decode("utf-8", "replace")
    except subprocess.TimeoutExpired as exc:
        code, err = None, (exc.stderr or b"").decode("utf-8", "replace")
    elapsed = time.perf_counter() - t0
    path.unlink(missing_ok=True)
    return {"case": case, "code": code, "err": err, "elapsed": elapsed, "bad": verdict(code, err, elapsed, timeout)}


def report_bad(result: dict, out: Path) -> None:
    case = result["case"]
    stem = f"case{case.index:05d}-{Path(case.base).stem}"
    (out / f"{stem}.yaml").write_bytes(case.data)
    lines = [f"command:   launchopt {' '.join(case.argv(stem + '.yaml'))}", f"base:      {case.base}",
             f"mutations: {'; '.join(case.mutations)}", f"outcome:   {result['bad']}",
             f"exit:      {result['code']}", f"time:      {result['elapsed']:.2f} s", "stderr:", result["err"]]
    (out / f"{stem}.txt").write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=2000, help="how many cases (default 2000)")
    parser.add_argument("--seed", type=int, default=1, help="the run's seed (default 1)")
    parser.add_argument("--start", type=int, default=0, help="number of the first case (default 0)")
    parser.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds a case may take (default 60)")
    parser.add_argument("--solve-share", type=float, default=0.1, help="share of solve cases (default 0.1)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "fuzz", help="where bad cases go")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    exits, bad, commands = collections.Counter(), collections.Counter(), collections.Counter()
    slowest = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        work = Path(tmp)
        todo = cases(args.cases, args.seed, args.start, solve_share=args.solve_share)
        for i, result in enumerate(pool.map(lambda c: run_case(c, args.timeout, work), todo), 1):
            case = result["case"]
            exits[(case.command, "timeout" if result["code"] is None else f"exit {result['code']}")] += 1
            commands[case.command] += 1
            slowest = sorted(slowest + [(result["elapsed"], case.index)], reverse=True)[:5]
            if result["bad"]:
                bad[result["bad"] if not result["bad"].startswith("took") else "timeout"] += 1
                report_bad(result, args.out)
                print(f"[{i}/{args.cases}] case {case.index} ({case.base}, {case.command}): {result['bad']}",
                      file=sys.stderr, flush=True)
            elif i % 100 == 0:
                print(f"[{i}/{args.cases}] ...", file=sys.stderr, flush=True)
    lines = [f"fuzz: {args.cases} cases (seed {args.seed}, from case {args.start}), "
             f"{', '.join(f'{n} {c}' for c, n in sorted(commands.items()))}, {time.perf_counter() - t0:.0f} s",
             *(f"  {command:<10} " + ", ".join(f"{k} {v}" for (c, k), v in sorted(exits.items()) if c == command)
               for command in sorted(commands)),
             "  bad cases  " + (", ".join(f"{k} {v}" for k, v in sorted(bad.items())) or "none")
             + (f" (in {args.out})" if bad else ""),
             "  slowest    " + ", ".join(f"case {i} {t:.1f} s" for t, i in slowest)]
    (args.out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
