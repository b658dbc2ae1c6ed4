"""Synthetic sensing: the person as capsules, and the sensors that see them.

- :mod:`~svcctl.core.sensing.human`: :class:`UrdfHuman` (the example-robot-data human, posed
  by a walking gait and reach gestures) and :class:`CylinderHuman`, with their true footprint.
- :mod:`~svcctl.core.sensing.depth_camera`: organized point clouds by exact ray casting.
- :mod:`~svcctl.core.sensing.laser_scanner`: 2D scans of the capsules' cross-sections.
- :mod:`~svcctl.core.sensing.faults`: point-level faults (lost points, clutter).
"""
