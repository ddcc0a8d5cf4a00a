"""``cosim sweep``: parameter studies, each case a full co-simulation.

  * ``cosim.sweep.design``  -- what varies over which values (grids, random designs, study files)
  * ``cosim.sweep.execute`` -- running the cases (worker side, local processes, Dask)
  * ``cosim.sweep.cli``     -- the command line, the plan, ``summary.csv``, figures
"""
from .cli import (CONTROLLERS, ENV_CRASH, ENV_INTERRUPT, MEASURES, add_sweep_parser, cmd_sweep, main,
                  make_figures)

__all__ = ["CONTROLLERS", "ENV_CRASH", "ENV_INTERRUPT", "MEASURES", "add_sweep_parser", "cmd_sweep", "main",
           "make_figures"]
