"""The one definition of a throw: phases, events, hand-overs, drag, quantities.

:mod:`.spec` declares a model and a throw as plain frozen data; :func:`define` builds the
CasADi Functions that the simulator, every NLP transcription and the release scan consume.
"""

from .definition import BASE_QUANTITIES, PhaseDefinition, ThrowDefinition, ThrowSpec, define, point_mass_mechanism
from .spec import (
                   AtTime,
                   CdTable,
                   Condition,
                   Contact,
                   Drag,
                   LaunchPhase,
                   Model,
                   OnEvent,
                   Preset,
                   Pulses,
                   PulseScheme,
                   Release,
                   Tension,
                   Throw,
                   Value,
                   as_expression,
)

__all__ = [
    "AtTime", "BASE_QUANTITIES", "CdTable", "Condition", "Contact", "Drag", "LaunchPhase", "Model", "OnEvent",
    "PhaseDefinition", "Preset", "PulseScheme", "Pulses", "Release", "Tension", "Throw", "ThrowDefinition",
    "ThrowSpec", "Value", "as_expression", "define", "point_mass_mechanism",
]
