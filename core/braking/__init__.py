"""Braking: the stop time (Eq. 3), the available stop time (Eq. 4), the safe joint velocity
band (Eq. 5-6) and the discrete robot's roll-out, and the bounds the next command may take.
"""
