"""Stage 1 of the pipeline: a `Design` becomes parts (solids, named joint frames, mass properties).

`geometry` imports no other stage. CAD (cadquery) is imported only by the modules that build solids.
"""

from geometry.design import NAMED, Design, parse_designs
from geometry.errors import DesignError, GeometryError, SolidError, SpecError
from geometry.spec import RobotSpec, default_spec

__all__ = [
    "NAMED", "Design", "DesignError", "GeometryError", "RobotSpec", "SolidError", "SpecError",
    "default_spec", "parse_designs",
]
