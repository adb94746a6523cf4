"""FMU access: build and locate the FMUs, open them, linearise the plant FMU."""

from .access import FMU, CoSimulation, ModelExchange, ModelInfo, read_model
from .build import build_fmus, export_fmus, fmi_headers_dir, fmu_path
from .linearize import compare_jacobians, fmu_nlsys, linearize_fmu

__all__ = ["FMU", "CoSimulation", "ModelExchange", "ModelInfo", "read_model", "build_fmus",
           "export_fmus", "fmi_headers_dir", "fmu_path", "compare_jacobians", "fmu_nlsys",
           "linearize_fmu"]
