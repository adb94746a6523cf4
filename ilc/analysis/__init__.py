"""Linear convergence analysis: lifted trial models, sampled loops, conditions.

Pure maths on linear models and gains: nothing here opens an FMU.  The
submodules load on first use (``ilc.analysis.TrialModel`` imports
:mod:`ilc.analysis.lifted`): the lifted models and the conditions need scipy,
which a run or a report that only steps the FMU does not import.
"""

from .._lazy import lazy_exports

#: where each exported name lives
_EXPORTS = {
    "TrialModel": "lifted",
    **dict.fromkeys(("arimoto", "continuous_conditions", "frequency_condition",
                     "iteration_operator", "learned_signal", "lifted_conditions",
                     "operator_spectral_radius", "trial_frequency_condition"), "conditions"),
    **dict.fromkeys(("check_sampled_loop", "critical_step", "digital_gain_limit",
                     "largest_step", "loop_stability", "sampled_loop_radius"), "sampled"),
}

__all__ = list(_EXPORTS)


_SUBMODULES = ("conditions", "hardware", "lifted", "sampled")


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS, _SUBMODULES)
