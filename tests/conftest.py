"""Shared paths, options and helpers of the test-suite (``from conftest import ...``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from launchopt.cli import main
from launchopt.simulate import IntegratorOptions, Pulses, Throw, start_state

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
PAPER = PROBLEMS / "paper"
PEERS = PROBLEMS / "peers"

#: Standard gravity of the paper's conditional units and of the peer tools.
G = 9.81

#: CVODES at the tolerances the verification uses.
TIGHT = IntegratorOptions(rtol=1e-12, atol=1e-12)


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``launchopt ARGV`` in this process: exit code, stdout, stderr."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def pulse_rates(model, parameters: dict, q0, pulses: Pulses) -> np.ndarray:
    """The generalized rates the pulses give a body at rest at ``q0``."""
    initial = dict(zip(model.mechanism.coordinates, map(float, q0)))
    x0 = start_state(Throw(model, parameters, initial, launch=pulses))
    return x0[model.mechanism.nq:]
