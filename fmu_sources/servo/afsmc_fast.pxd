# C types for the compiled twin of afsmc_fast.py (cosim/build.py; the .py stays the source).
from . cimport libm as math
