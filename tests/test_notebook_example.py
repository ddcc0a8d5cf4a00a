"""The example notebook (examples/notebook/paper_scenario.ipynb) runs, cell by cell, in a Jupyter
kernel (nbclient, the ``python3`` kernel of this interpreter), and is committed without outputs.

The kernel takes the session's FMUs through ``$COSIM_FMU_DIR`` (a user's kernel without it builds
them on first use, as ``cosim.run`` does); it runs in a scratch folder, which the notebook must
leave empty (its runs are kept in memory).
"""
from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import pytest

from cli_helpers import copy_fmus

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "examples" / "notebook" / "paper_scenario.ipynb"

nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed (pip install -e '.[test]')")
nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (pip install -e '.[test]')")
pytest.importorskip("ipykernel", reason="ipykernel is not installed (pip install -e '.[test]')")


class Tables(HTMLParser):
    """The tables of an HTML output: per table, its rows of cell texts."""

    def __init__(self, text: str):
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.images: list[str] = []
        self._cell = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = ""
        elif tag == "img":
            self.images.append(dict(attrs).get("src", ""))

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append(self._cell)
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data


def test_the_notebook_is_committed_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)
    assert nb.metadata.kernelspec.name == "python3"


@pytest.fixture(scope="module")
def executed(tmp_path_factory, fmu_path):
    """The notebook after a run of every cell, in a scratch folder (and that folder)."""
    fmus = copy_fmus(tmp_path_factory.mktemp("notebook_fmus"), fmu_path, ("DCMotor", "AFSMC", "SMC", "PID"))
    work = tmp_path_factory.mktemp("notebook_work")
    private = tmp_path_factory.mktemp("notebook_private")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    with pytest.MonkeyPatch.context() as mp:
        # the kernel inherits this environment: the session's FMUs, matplotlib's inline backend
        # (a test run's MPLBACKEND=Agg would override it), a temporary folder of its own (which
        # the runs kept in memory must leave empty), and IPython's and Jupyter's folders in the
        # test's (not the user's home)
        mp.setenv("COSIM_FMU_DIR", str(fmus))
        mp.delenv("MPLBACKEND", raising=False)
        for name in ("tmp", "ipython", "runtime"):
            (private / name).mkdir()
        mp.setenv("TMPDIR", str(private / "tmp"))
        mp.setenv("IPYTHONDIR", str(private / "ipython"))
        mp.setenv("JUPYTER_RUNTIME_DIR", str(private / "runtime"))
        client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                         resources={"metadata": {"path": str(work)}})
        client.execute()            # raises CellExecutionError, naming the cell, when one fails
    assert list((private / "tmp").iterdir()) == []
    return nb, work


def _outputs(cell, kind: str) -> list:
    return [o for o in cell.outputs if o.output_type == kind]


def test_every_cell_runs_without_error_and_leaves_the_folder_empty(executed):
    nb, work = executed
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        assert cell.execution_count is not None
        assert not _outputs(cell, "error"), cell.source
        stderr = "".join(o.text for o in _outputs(cell, "stream") if o.name == "stderr")
        assert stderr == "", f"{cell.source!r} wrote on stderr: {stderr}"
    assert list(work.iterdir()) == []


def test_the_results_show_their_tables_and_figures(executed):
    nb, _ = executed
    shown = [Tables(o.data["text/html"]) for cell in nb.cells if cell.cell_type == "code"
             for o in _outputs(cell, "execute_result") if "text/html" in o.data]
    assert len(shown) == 2                   # the run, the comparison
    run, comparison = shown
    measures = [row[0] for row in run.tables[0][1:]]
    assert run.tables[0][0] == ["measure", "value", "unit"] and "rms_tracking_error" in measures
    assert all(row[1] not in ("", "undefined") for row in run.tables[0][1:])
    assert [row[0] for row in comparison.tables[0][1:]] == ["afsmc", "smc", "pid"]
    for page in shown:
        [src] = page.images
        assert src.startswith("data:image/png;base64,iVBORw0KGgo")    # base64 of the PNG signature
    # the matplotlib cell draws inline
    images = [o for cell in nb.cells if cell.cell_type == "code" for o in _outputs(cell, "display_data")
              if "image/png" in o.data]
    assert len(images) == 1
    printed = "".join(o.text for cell in nb.cells if cell.cell_type == "code" for o in _outputs(cell, "stream"))
    assert "smallest rms tracking error: afsmc" in printed


def test_the_kernel_runs_this_cosim(executed):
    """The kernel imported the cosim of this checkout (its version is the first cell's value)."""
    import cosim
    nb, _ = executed
    first = next(c for c in nb.cells if c.cell_type == "code")
    [out] = _outputs(first, "execute_result")
    assert out.data["text/plain"] == repr(cosim.__version__)
