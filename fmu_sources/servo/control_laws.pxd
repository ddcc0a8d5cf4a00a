# C types for the compiled twin of control_laws.py (cosim/build.py; the .py stays the source).
from . cimport libm as math
