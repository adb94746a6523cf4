"""Learning laws: trial records, operators, the law protocol and its registry.

Importing this package registers the laws shipped with it: ``current``,
``previous``, ``combined``, ``paper-steps``, ``none``, ``norm-optimal`` and
``hardware-norm-optimal``.  The two norm-optimal laws need scipy: their
modules (and ``NormOptimal``, ``RiccatiSolver``, ``HardwareNormOptimal``,
``SampledDelayedModel`` here) load when first used.
"""

from .._lazy import lazy_exports
from .base import LAWS, LearningLaw, LiftedParts, law_class, law_types, register_law
from .classic import Combined, CurrentCycle, PaperSteps, PreviousCycle, Repeat
from .operators import PD, D, Gain, P, QFilter, gain_matrix, shifted
from .record import TraceSelection, TrialRecord

# in the order the eager imports registered them
LAWS.defer("hardware-norm-optimal", f"{__name__}.hardware")
LAWS.defer("norm-optimal", f"{__name__}.norm_optimal")

#: the names of the modules loaded on first use
_LAZY = {"HardwareNormOptimal": "hardware", "SampledDelayedModel": "hardware",
         "NormOptimal": "norm_optimal", "RiccatiSolver": "norm_optimal"}

__all__ = ["TrialRecord", "TraceSelection", "Gain", "P", "D", "PD", "QFilter", "gain_matrix",
           "shifted",
           "LearningLaw", "LiftedParts", "LAWS", "register_law", "law_class", "law_types",
           "PreviousCycle", "CurrentCycle", "Combined", "PaperSteps", "Repeat", "NormOptimal",
           "RiccatiSolver", "HardwareNormOptimal", "SampledDelayedModel"]


__getattr__, __dir__ = lazy_exports(globals(), _LAZY)
