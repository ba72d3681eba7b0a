"""The pythonfmu slave scripts, one per FMU; each is an FMU's entry point, not a library module."""
