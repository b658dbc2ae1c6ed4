"""Control (paper Section III): the task and its time scaling, Eq. 7 and 9, the QP of Eq. 10,
the controller step, the baseline modes and the bounds from the robot's links.
"""
