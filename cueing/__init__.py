"""The numeric cueing core: resampling, classical washout, YWF, ROMA, AWF, platform limits.

Pure and deterministic, one 10 ms tick at a time: no clocks, sockets, threads, UI, jsbsim,
pymavlink or viser.
"""
