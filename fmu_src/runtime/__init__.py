"""The pythonfmu shim that every Python FMU bundles: the slave base class, described variables,
model-description completion and the build-provenance checks. No physics."""
