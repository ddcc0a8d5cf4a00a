#!/usr/bin/env python3
"""A tour of the Python API, notebook style: each ``# %%`` cell runs on its own in Jupyter,
VS Code or Spyder, and the whole file runs as a script.

    python examples/api_tour.py [FOLDER] [--stop-time S]

It runs the paper's system for a short time, reads its trajectories and measures, swaps a
parameter and the controller, compares the three built-in controllers, draws the figures
into FOLDER (default ``api_tour_out``; an earlier tour there is replaced) and runs a small
parameter sweep. The stop time is short (default 2.5 s: the paper's measures start at
t = 2 s); the paper itself runs 10 s.
"""
# %% Setup: the folder the figures go to, the run length
import argparse
import shutil
from pathlib import Path

import numpy as np

import cosim

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
parser.add_argument("folder", nargs="?", default="api_tour_out", help="where the figures go (replaced)")
parser.add_argument("--stop-time", type=float, default=2.5, help="length of every run [s] (default 2.5)")
args, _ = parser.parse_known_args()          # parse_known_args: a notebook kernel adds its own
out = Path(args.folder)
if (out / "tour.txt").is_file():             # the folder of an earlier tour: start afresh
    shutil.rmtree(out)
out.mkdir(parents=True, exist_ok=True)
(out / "tour.txt").write_text("written by examples/api_tour.py\n")
T = args.stop_time
print(f"servo-cosim {cosim.__version__}; runs of {T:g} s")

# %% One run of the paper's system (AFSMC), kept in memory
res = cosim.run(stop_time=T)
print(res)
t = res["time"]
error = res["plant.theta"] - res["controller.theta_ref"]
print(f"{len(t)} rows, columns: {', '.join(res.columns[:6])}, ...")
print(f"max |tracking error| over the run: {np.max(np.abs(error)):.3g} rad")
print("measures:", {k: (None if v is None else float(f"{v:.4g}")) for k, v in res.measures.items()})

# %% Parameters come from the FMUs' modelDescriptions: list them, then change one
plant_params = cosim.parameters("DCMotor")
print("DCMotor parameters:", ", ".join(plant_params))
sigma0 = plant_params["sigma0"]
print(f"sigma0 = {sigma0['start']} {sigma0['unit']}: {sigma0['description']}")
stiffer = cosim.run(stop_time=T, params={"plant.sigma0": 2 * sigma0["start"]})
print("with twice sigma0, rms tracking error:", stiffer.measures["rms_tracking_error"])

# %% The paper's figures of the first run, as PNG files
for path in res.plot(out / "paper", overwrite=True):
    print("figure:", path)

# %% Compare the built-in controllers on a robustness scenario
cmp = cosim.compare_controllers(["afsmc", "smc", "pid"], scenario="friction_double", stop_time=T)
for row in cmp.rows:
    print(f"{row['controller']:6s} rms {row['rms_tracking_error']:.3g} rad, "
          f"control TV {row['control_tv_per_s']:.3g} V/s")
best = cmp.table["controller"][np.nanargmin(cmp.table["rms_tracking_error"])]
print("smallest rms tracking error:", best)
for path in cmp.plot(out / "compare", overwrite=True):
    print("figure:", path)

# %% A small parameter sweep: Coulomb friction against the load amplitude (source 2)
sw = cosim.parameter_sweep({"plant.F_c": [1.5, 3.0], "source.2.amplitude": [5.0, 10.0]}, stop_time=T,
                           workers=1)
print(f"{len(sw.summary)} cases, {sw.failed} failed")
for row in sw.rows:
    print(f"F_c = {row['plant.F_c']:4.1f} N.m, load amplitude {row['source.2.amplitude']:4.1f} N.m: "
          f"rms {row['rms_tracking_error']:.3g} rad")

# %% Errors are one line, as on the command line
try:
    cosim.run(stop_time=T, params={"plant.sigma_0": 300})
except cosim.ConfigError as err:
    print("refused:", err)
print("tour done; figures in", out)
