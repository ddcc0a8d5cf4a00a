# C types for the compiled twin of fuzzy.py (cosim/build.py; the .py stays the source).
from . cimport libm as math
