"""Optimal design: the NLP of a throw, its transcriptions, the global scan, IPOPT, verification.

See :mod:`launchopt.optimize.designer` for the strategy and
:mod:`launchopt.optimize.transcription` for the transcriptions.
"""

from .designer import design_nlp, solve_design
from .nlp import DesignNLP, SymbolicThrow
from .solution import ConstraintReport, Solution
from .spec import QUANTITY_NAMES, Constraint, Design, SolverOptions, Variable

__all__ = [
    "QUANTITY_NAMES",
    "Constraint",
    "ConstraintReport",
    "Design",
    "DesignNLP",
    "SolverOptions",
    "Solution",
    "SymbolicThrow",
    "Variable",
    "design_nlp",
    "solve_design",
]
