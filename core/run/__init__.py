"""Running a pipeline: the simulation loop, the separation between measurements, the
independent compliance monitor, coverage and the verdict.
"""
