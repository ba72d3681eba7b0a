"""Build tooling: turns ``fmu_src`` into FMUs and keeps the generated docs tables current.

Nothing here goes inside an FMU; what an FMU contains lives in ``fmu_src``.
"""
