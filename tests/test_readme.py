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


def test_readme_keeps_to_what_a_user_needs_first():
    """The README's top-level sections are the user's; references live in docs/ and are linked."""
    headings = re.findall(r"(?m)^## (.+)$", README)
    for needed in ("Quick start", "What you get", "Results on the paper scenario", "Using the FMUs in other tools",
                   "Development"):
        assert needed in headings, needed
    assert headings[0] == "Quick start"
    assert "### DCMotor" not in README and "generated:fmus" not in README     # the FMU reference is in docs/fmus.md
    for doc in ("docs/design.md", "docs/fmus.md", "docs/results.md"):
        assert f"]({doc})" in README, doc


def test_results_page_is_generated_from_the_reports():
    mod = _update_module()
    page = (ROOT / "docs" / "results.md").read_text()
    assert page == mod.results_page(page)
    for name in re.findall(r"\]\(figures/([^)]+)\)", page):
        assert (ROOT / "docs" / "figures" / name).stat().st_size > 5000


def test_results_section_is_the_committed_comparison():
    mod = _update_module()
    body = mod.section(README, "results")
    table = (ROOT / "docs" / "results" / "compare" / "comparison.md").read_text()
    assert table.strip() in body
    for name in re.findall(r"\(docs/figures/([^)]+)\)", body):
        assert (ROOT / "docs" / "figures" / name).stat().st_size > 5000


def test_design_defaults_are_generated_from_the_metadata():
    mod = _update_module()
    design = (ROOT / "docs" / "design.md").read_text()
    assert mod.section(design, "defaults").strip() == mod.defaults_section().strip()


def _project_texts():
    for folder in ("cosim", "fmu_sources", "docs", "benchmarks", "tests"):
        for path in (ROOT / folder).rglob("*"):
            if path.suffix in (".py", ".md", ".toml", ".c") and path.name != "test_readme.py":
                yield path
    yield ROOT / "README.md"


def test_no_text_cites_a_design_document_outside_the_repository():
    stale = [str(p.relative_to(ROOT)) for p in _project_texts() if "DESIGN.md" in p.read_text(errors="replace")]
    assert not stale, f"cite docs/design.md instead of DESIGN.md in: {stale}"


def test_relative_links_of_the_documents_resolve():
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for doc in docs:
        for target in re.findall(r"\]\(([^)#:\s]+)(?:#[^)]*)?\)", doc.read_text()):
            if not (doc.parent / target).exists():
                broken.append(f"{doc.relative_to(ROOT)} -> {target}")
    assert not broken, broken


def test_fmu_reference_is_generated_from_the_metadata():
    mod = _update_module()
    assert (ROOT / "docs" / "fmus.md").read_text() == mod.fmu_reference()
