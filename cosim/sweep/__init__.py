"""``cosim sweep``: parameter studies, each case a full co-simulation.

  * ``cosim.sweep.design``  -- what varies over which values (grids, random designs, study files)
  * ``cosim.sweep.execute`` -- running the cases (worker side, local processes, Dask)
  * ``cosim.sweep.runner``  -- a whole sweep: the plan, ``summary.csv``, ``sweep.json``, figures
    (``run_sweep(SweepOptions(...))``; the command line in cosim.cli and ``cosim.sweep()``
    of the Python API call it)
"""
from .runner import (CONTROLLERS, ENV_CRASH, ENV_INTERRUPT, MEASURES, SweepOptions, SweepOutcome, make_figures,
                     run_sweep)

__all__ = ["CONTROLLERS", "ENV_CRASH", "ENV_INTERRUPT", "MEASURES", "SweepOptions", "SweepOutcome", "make_figures",
           "run_sweep"]
