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


def test_the_suite_timer_runs_the_readme_test_command():
    """benchmarks/suite_time.py times the command the README gives (and CI runs), so the
    README's suite time is that command's."""
    spec = importlib.util.spec_from_file_location("suite_time", ROOT / "benchmarks" / "suite_time.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    words = quick_start_commands()[1].split()
    assert mod.readme_test_args() == words[words.index("pytest") + 1:]
    assert "-n" in mod.readme_test_args()           # on every core (pytest-xdist)


def test_readme_is_a_front_door():
    """What this is and the paper's figures 2 and 3 before anything else, then the two commands,
    then how to run one's own controller; the manual lives in docs/ and is linked."""
    headings = re.findall(r"(?m)^## (.+)$", README)
    assert headings[:2] == ["Quick start", "Run your own controller"], headings
    for needed in ("What you get", "Use from Python", "Results on the paper scenario", "Using the FMUs in other tools",
                   "Documentation", "Development"):
        assert needed in headings, needed
    intro = README[:README.index("## Quick start")]
    assert "](docs/figures/fig2_friction.png)" in intro and "](docs/figures/fig3_load.png)" in intro
    assert len(README.splitlines()) < 200, "the README is a front door, the manual goes in docs/"
    assert "### DCMotor" not in README and "generated:fmus" not in README     # the FMU reference is in docs/fmus.md


def test_every_document_is_reached_from_the_readme():
    """Every page in docs/ can be found by following links from the README."""
    seen, todo = set(), [ROOT / "README.md"]
    while todo:
        doc = todo.pop()
        for target in re.findall(r"\]\(([^)#:\s]+\.md)(?:#[^)]*)?\)", doc.read_text()):
            path = (doc.parent / target).resolve()
            if path.is_file() and path not in seen:
                seen.add(path)
                todo.append(path)
    unreached = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if p.resolve() not in seen]
    assert not unreached, f"docs not linked from the README or a page it links: {unreached}"


def test_readme_own_controller_commands_are_the_examples():
    """The README's own-controller commands are the example's, which tests/test_user_fmus.py runs."""
    block = re.search(r"## Run your own controller.*?```bash\n(.*?)```", README, re.S).group(1)
    example = (ROOT / "examples" / "pd_controller" / "README.md").read_text()
    commands = [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]
    assert len(commands) == 3 and commands[0].startswith("cosim build examples/")
    listed = {line.split("#")[0].strip() for line in example.splitlines()}
    assert set(commands) <= listed, set(commands) - listed


def test_suite_sentence_is_the_recorded_run():
    mod = _update_module()
    record = ROOT / "benchmarks" / "results" / "suite.json"
    import json
    assert mod.section(README, "suite") == mod.suite_section(json.loads(record.read_text()))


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
