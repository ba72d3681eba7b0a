"""A generic FMI 2.0 co-simulation engine on fmpy: loading FMUs, the master, FMU log capture.

Nothing here knows the WAcrobot: the engine sees FMUs, variable names and connections.
"""
