"""Linear convergence analysis: lifted trial models, sampled loops, conditions.

Pure maths on linear models and gains: nothing here opens an FMU.
"""

from .conditions import (
    arimoto,
    continuous_conditions,
    frequency_condition,
    iteration_operator,
    learned_signal,
    lifted_conditions,
    operator_spectral_radius,
    trial_frequency_condition,
)
from .lifted import TrialModel
from .sampled import (
    check_sampled_loop,
    critical_step,
    digital_gain_limit,
    largest_step,
    loop_stability,
    sampled_loop_radius,
)

__all__ = ["TrialModel", "arimoto", "continuous_conditions", "frequency_condition",
           "iteration_operator", "learned_signal", "lifted_conditions",
           "operator_spectral_radius", "trial_frequency_condition", "check_sampled_loop",
           "critical_step", "digital_gain_limit", "largest_step", "loop_stability",
           "sampled_loop_radius"]
