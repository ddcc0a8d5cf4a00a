#!/usr/bin/env python3
"""Build every FMU in fmu_sources/ into build/fmus/ (see ``cosim/build.py``)."""
import sys

from cosim.build import main

if __name__ == "__main__":
    sys.exit(main())
