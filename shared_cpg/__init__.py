"""The code a robot shares between the simulator and the Raspberry Pi: standard library only.

* :mod:`shared_cpg.body` - the module tree placed on the body grid (SPEC 1);
* :mod:`shared_cpg.cpg` - the CPG network and its exact propagation (SPEC 3);
* :mod:`shared_cpg.steering` - theta, g(theta) and the left/right split (SPEC 4);
* :mod:`shared_cpg.fitness` - the point-navigation scorer (SPEC 5);
* :mod:`shared_cpg.robot_json` - the versioned ``robot.json`` format;
* :mod:`shared_cpg.controller` - CPG + steering, the brain called at every control tick.
"""

from .body import (
    BRICK,
    CORE,
    FACES,
    HINGE,
    MAX_MODULES,
    Body,
    BodyError,
    ModuleSpec,
    PlacedModule,
    build_body,
)
from .controller import Controller
from .cpg import JOINT_RANGE_RAD, BrainParameters, Connection, CpgNetwork, cpg_matrix, neighbour_pairs
from .fitness import (
    PHYSICAL_TARGETS,
    SIM_TARGETS,
    NavigationScore,
    path_length,
    point_navigation_fitness,
)
from .robot import Robot
from .robot_json import (
    RobotFileError,
    dumps_robot,
    load_robot,
    loads_robot,
    robot_from_dict,
    robot_sha256,
    robot_to_dict,
    save_robot,
)
from .steering import heading_error, slowdown, steer, wrap_angle

__all__ = [
    "BRICK",
    "CORE",
    "FACES",
    "HINGE",
    "JOINT_RANGE_RAD",
    "MAX_MODULES",
    "PHYSICAL_TARGETS",
    "SIM_TARGETS",
    "Body",
    "BodyError",
    "BrainParameters",
    "Connection",
    "Controller",
    "CpgNetwork",
    "ModuleSpec",
    "NavigationScore",
    "PlacedModule",
    "Robot",
    "RobotFileError",
    "build_body",
    "cpg_matrix",
    "dumps_robot",
    "heading_error",
    "load_robot",
    "loads_robot",
    "neighbour_pairs",
    "path_length",
    "point_navigation_fitness",
    "robot_from_dict",
    "robot_sha256",
    "robot_to_dict",
    "save_robot",
    "slowdown",
    "steer",
    "wrap_angle",
]

__version__ = "0.1.0"
