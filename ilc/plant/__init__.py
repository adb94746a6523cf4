"""The plant: its vocabulary (from the FMU specs) and its equations."""

from .model import (
    derived_constants,
    input_to_acceleration,
    jacobian,
    output_matrix,
    pendulum_model,
    plant_parameters,
    rhs,
    upright_model,
)
from .vocabulary import (
    CLOSED_LOOP,
    ERROR_NAMES,
    INPUT_NAMES,
    MODEL_NAMES,
    PARAMETER_NAMES,
    PLANT,
    STATE_NAMES,
    TABLE1,
    Actuation,
)

__all__ = ["Actuation", "PLANT", "CLOSED_LOOP", "MODEL_NAMES", "STATE_NAMES", "INPUT_NAMES",
           "PARAMETER_NAMES", "TABLE1", "ERROR_NAMES", "plant_parameters",
           "derived_constants", "rhs", "input_to_acceleration", "jacobian", "output_matrix",
           "upright_model", "pendulum_model"]
