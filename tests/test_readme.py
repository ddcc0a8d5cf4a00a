"""The README is the front door: its quick start is what CI runs, and its generated
sections match the code and the committed measurements."""
import importlib.util
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _update_module():
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "docs" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def quick_start_commands():
    block = re.search(r"## Quick start.*?```bash\n(.*?)```", README, re.S).group(1)
    return [line for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_quick_start_is_two_commands_install_and_test():
    install, test = quick_start_commands()
    assert install.startswith("pip install") and "cosim run" in install
    assert "pytest" in test


def test_ci_runs_the_readme_test_command():
    script = (ROOT / ".ci" / "run").read_text()
    extract = re.search(r"test_cmd=\$\((awk .*?README.md)\)", script).group(1)
    out = subprocess.run(["bash", "-c", extract], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == quick_start_commands()[1]


def test_fmu_tables_are_generated_from_the_metadata():
    mod = _update_module()
    assert mod.section(README, "fmus").strip() == mod.fmus_section().strip()


def test_results_section_is_the_committed_comparison():
    mod = _update_module()
    body = mod.section(README, "results")
    table = (ROOT / "docs" / "results" / "compare" / "comparison.md").read_text()
    assert table.strip() in body
    for name in re.findall(r"\(docs/figures/([^)]+)\)", body):
        assert (ROOT / "docs" / "figures" / name).stat().st_size > 5000
