"""The plain-Python core: the paper's model, roads, controller and metrics.

No ROS import anywhere below this package, so it runs and tests on its own.
"""

from .air_spring import AirSpringConstants
from .controller import PIDController
from .metrics import RunningMetrics
from .params import (
    ActuatorParams,
    AirSpringParams,
    Configuration,
    ControllerParams,
    ParameterError,
    RoadParams,
    RunParams,
    SuiteConfig,
    VehicleParams,
    param_fields,
)
from .plant import PlantDivergedError, PlantSample, QuarterCarPlant
from .road import RoadProfile, make_road
from .simulate import SimulationResult, run_closed_loop

__all__ = [
    "ActuatorParams", "AirSpringConstants", "AirSpringParams", "Configuration",
    "ControllerParams", "ParameterError", "PIDController", "PlantDivergedError",
    "PlantSample", "QuarterCarPlant", "RoadParams", "RoadProfile", "RunParams",
    "RunningMetrics", "SimulationResult", "SuiteConfig", "VehicleParams",
    "make_road", "param_fields", "run_closed_loop",
]
