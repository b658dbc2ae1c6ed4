"""Perception: from a point cloud to the separation ``d_s`` between person and robot.

Paper Sec. IV / Fig. 4: the human point cloud is projected onto the base XY plane and enclosed
in a minimum-area ellipse; the robot workspace is projected and enclosed in a circle; ``d_s`` is
the distance between the two, minus the sensor's position uncertainty ``Z_d``.
"""

from ..robot.workspace import (
    Circle,
    smallest_enclosing_circle,
    workspace_circle_auto,
)
from .clustering import Clusters, cluster_xy
from .ellipse import (
    ClosestPoint,
    Ellipse,
    EllipseCircleDistance,
    closest_point_on_ellipse,
    ellipse_circle_distance,
    min_area_enclosing_ellipse,
    point_ellipse_distance,
)
from .pipeline import Perception, PerceptionConfig, PerceptionResult, Person

__all__ = [
    "Circle",
    "ClosestPoint",
    "Clusters",
    "Ellipse",
    "EllipseCircleDistance",
    "Perception",
    "PerceptionConfig",
    "PerceptionResult",
    "Person",
    "closest_point_on_ellipse",
    "cluster_xy",
    "ellipse_circle_distance",
    "min_area_enclosing_ellipse",
    "point_ellipse_distance",
    "smallest_enclosing_circle",
    "workspace_circle_auto",
]
