"""Optimal design: the NLP of a throw, its transcriptions, the global scan, IPOPT, verification.

See :mod:`launchopt.optimize.designer` for the strategy (its global search in
:mod:`launchopt.optimize.search`, its verification in :mod:`launchopt.optimize.verify`) and
:mod:`launchopt.optimize.transcription` for the transcriptions.
"""

from .context import design_nlp
from .designer import solve_design
from .nlp import Branch, DesignNLP
from .solution import ConstraintReport, Solution
from .spec import QUANTITY_NAMES, Constraint, Design, DesignProblem, PathConstraint, SolverOptions, Variable

__all__ = [
    "QUANTITY_NAMES",
    "Branch",
    "Constraint",
    "ConstraintReport",
    "Design",
    "DesignNLP",
    "DesignProblem",
    "PathConstraint",
    "SolverOptions",
    "Solution",
    "Variable",
    "design_nlp",
    "solve_design",
]
