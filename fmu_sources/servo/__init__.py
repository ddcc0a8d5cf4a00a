"""Physics, control laws, parameter metadata and the FMI wrapper shared by the FMUs.

Modules here import one another relatively only: the build copies this package into each
FMU under a unique name, with compiled twins of some modules when it can
(:mod:`.compiled`).
"""
from .compiled import install as _install_compiled

_install_compiled(__name__, __path__[0])
