"""Physics, control laws, parameter metadata and the FMI wrapper shared by the FMUs.

Modules here import one another relatively only: the build copies this package into each
FMU under a unique name.
"""
