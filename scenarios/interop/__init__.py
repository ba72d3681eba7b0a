"""Interoperability with other FMI tools: SSP export and the libcosim cross-check."""
