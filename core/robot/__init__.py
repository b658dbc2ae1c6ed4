"""The robot: its URDF model, kinematics (Eq. 7's pose error), its body as capsules, the
kinematic robot that integrates commands through the limits, and the workspace circle.
"""
