"""Rosbag input and output: decode clouds, scans, joint states and tf; write bags atomically.

Every failure to read or write a bag surfaces as :class:`svcctl.core.errors.BagError` with one
line naming the file and what is wrong with it.
"""
