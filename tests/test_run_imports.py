"""``cosim run`` imports what it uses and nothing else: no matplotlib without figures, no
importlib.metadata (only ``--version`` needs the installed version), no user-script
builder, sweep or bench engine; with figures, matplotlib may load in this process or in a
figure worker."""
from __future__ import annotations

import json
import subprocess
import sys

from cli_helpers import cli_env, copy_fmus

PROBE = r"""
import json, sys
from cosim.cli import main
code = main(sys.argv[1:])
print("MODULES" + json.dumps(sorted(sys.modules)))
sys.exit(code)
"""


def modules_of(args, tmp_path, fmu_dir, **env):
    p = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, cwd=tmp_path,
                       env=cli_env(fmu_dir, tmp_path, **env), timeout=600)
    assert p.returncode == 0, p.stderr
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("MODULES")][-1]
    return set(json.loads(line[len("MODULES"):]))


def test_run_imports_only_what_it_uses(tmp_path, fmu_path):
    fmu_dir = copy_fmus(tmp_path / "fmus", fmu_path, ("DCMotor", "AFSMC"))
    mods = modules_of(["run", "--no-figures", "--stop-time", "0.2", "--out", str(tmp_path / "a")], tmp_path,
                      fmu_dir)
    assert "cosim.loop" in mods and "fmpy" in mods
    for unused in ("matplotlib", "importlib.metadata", "cosim.build_user", "cosim.sweep", "cosim.bench",
                   "cosim.figure_worker", "cosim.plots", "scipy", "pandas"):
        assert unused not in mods, unused
    # figures drawn by a worker: this process never imports matplotlib
    mods = modules_of(["run", "--stop-time", "0.2", "--out", str(tmp_path / "b")], tmp_path, fmu_dir,
                      COSIM_FIGURE_WORKERS=1)
    assert "cosim.figure_worker" in mods and "matplotlib" not in mods
    assert (tmp_path / "b" / "fig2_friction.png").is_file()
