"""Plant-FMU verification against reference traces (``wacrobot verify-plant``)."""
