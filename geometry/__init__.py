"""Stage 1 of the pipeline: a `Design` becomes parts (solids, named joint frames, mass properties).

`geometry` imports no other stage. CAD (cadquery) is imported only by the modules that build solids.
"""

from geometry.design import NAMED, Design, parse_designs
from geometry.errors import DesignError, DesignSpaceError, GeometryError, SolidError, SpecError
from geometry.space import DesignSpace, default_space, load_space
from geometry.spec import RobotSpec, default_spec

__all__ = [
    "NAMED", "Design", "DesignError", "DesignSpace", "DesignSpaceError", "GeometryError", "RobotSpec",
    "SolidError", "SpecError", "default_space", "default_spec", "load_space", "parse_designs",
]
