"""Sources of aircraft motion: JSBSim in-process, live MAVLink, recorded flight logs.

Each source converts units once, here, and emits :class:`cueing.types.MotionSample` stamped with
its own clock (sim time, autopilot boot time or log time).
"""
