#!/usr/bin/env python3
"""Build every FMU in fmu_sources/ (see ``cosim/build.py``), by default into the folder
``cosim run`` takes its FMUs from ($COSIM_FMU_DIR or ~/.cache/servo-cosim/fmus); ``--out DIR``
for another folder."""
import sys

from cosim.build import main

if __name__ == "__main__":
    sys.exit(main())
