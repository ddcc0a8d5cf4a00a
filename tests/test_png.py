"""cosim.png: our PNG encoder against Pillow's reader and against matplotlib's own savefig."""
from __future__ import annotations

import struct
import zlib

import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from cosim import output, png


def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, data) of every chunk, each CRC checked here (not by Pillow)."""
    assert data[:8] == png.SIGNATURE
    out, i = [], 8
    while i < len(data):
        (n,) = struct.unpack(">I", data[i:i + 4])
        kind, body = data[i + 4:i + 8], data[i + 8:i + 8 + n]
        (crc,) = struct.unpack(">I", data[i + 8 + n:i + 12 + n])
        assert crc == zlib.crc32(kind + body), kind
        out.append((kind, body))
        i += 12 + n
    return out


def _decoded(path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.mode == "RGBA"
        return np.asarray(im)


@pytest.mark.parametrize("block", [png.BLOCK_BYTES, 64, 1])
@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (5, 1), (37, 53), (200, 301)])
def test_random_pixels_come_back_exactly(tmp_path, shape, block, monkeypatch):
    """Whatever the image, and however its rows are cut into blocks (one row, a few, all)."""
    monkeypatch.setattr(png, "BLOCK_BYTES", block)
    rng = np.random.default_rng(sum(shape))
    pixels = rng.integers(0, 256, size=(*shape, 4), dtype=np.uint8)
    path = tmp_path / "x.png"
    path.write_bytes(png.encode_rgba(pixels, dpi=96))
    assert np.array_equal(_decoded(path), pixels)
    with Image.open(path) as im:
        assert im.info["dpi"] == pytest.approx((96, 96), abs=0.02)        # whole pixels per metre


def test_chunks_and_header():
    pixels = np.zeros((3, 4, 4), np.uint8)
    kinds = _chunks(png.encode_rgba(pixels, dpi=120, text={"Software": "x"}))
    assert [k for k, _ in kinds] == [b"IHDR", b"tEXt", b"pHYs", b"IDAT", b"IEND"]
    assert kinds[0][1] == struct.pack(">IIBBBBB", 4, 3, 8, 6, 0, 0, 0)
    assert kinds[1][1] == b"Software\0x"
    assert kinds[2][1] == struct.pack(">IIB", 4724, 4724, 1)       # 120 / 0.0254 m, rounded
    raw = zlib.decompress(kinds[3][1])
    assert [raw[i * 17] for i in range(3)] == [0, png.FILTER_UP, png.FILTER_UP]   # 1 + 4 * 4 bytes a row


@pytest.mark.parametrize("bad", [np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2, 4), np.uint16),
                                 np.zeros((0, 2, 4), np.uint8), np.zeros((4, 4), np.uint8)])
def test_pixels_of_another_layout_are_refused(bad):
    with pytest.raises(ValueError, match=r"PNG pixels: a \(height, width, 4\) uint8 array is needed"):
        png.encode_rgba(bad)


def _figure(dpi=100.0, facecolor="white"):
    fig = Figure(figsize=(3.2, 2.1), dpi=dpi, facecolor=facecolor)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    t = np.linspace(0, 3, 400)
    ax.plot(t, np.sin(7 * t), label="sin")
    ax.fill_between(t, -0.5, 0.5 * np.cos(3 * t), alpha=0.3)
    ax.set_title("a title, $\\alpha$ = 1", fontsize=8)
    ax.set_xlabel("time [s]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


@pytest.mark.parametrize("dpi,level,facecolor", [(120, 1, "white"), (110, 6, "white"), (80, 1, (1, 1, 1, 0.4)),
                                                 (57.5, 9, "0.9")])
def test_save_figure_writes_savefigs_pixels_and_metadata(tmp_path, dpi, level, facecolor):
    """The same pixels as matplotlib's own savefig (Pillow's encoder), a translucent ground too."""
    ours, theirs = tmp_path / "ours.png", tmp_path / "theirs.png"
    options = {"dpi": dpi, "pil_kwargs": {"compress_level": level}}
    assert png.save_options(_figure(facecolor=facecolor), {"format": "png", **options}) == (dpi, level)
    output.save_figure(_figure(facecolor=facecolor), ours, **options)
    _figure(facecolor=facecolor).savefig(theirs, format="png", **options)
    assert np.array_equal(_decoded(ours), _decoded(theirs))
    with Image.open(ours) as a, Image.open(theirs) as b:
        assert a.info == b.info                 # Software and dpi
    assert ours.stat().st_size < 1.25 * theirs.stat().st_size


def test_a_figure_keeps_its_dpi_after_a_save(tmp_path):
    fig = _figure(dpi=100)
    output.save_figure(fig, tmp_path / "a.png", dpi=150)
    assert fig.dpi == 100
    with Image.open(tmp_path / "a.png") as im:
        assert im.size == (480, 315)
    assert png.save_options(fig, {"format": "png", "dpi": 150}) == (150.0, 6)      # Pillow's default level


@pytest.mark.parametrize("options,settings", [
    ({"dpi": 100, "bbox_inches": "tight"}, {}),
    ({"dpi": 100, "transparent": True}, {}),
    ({"dpi": 100, "pil_kwargs": {"optimize": True}}, {}),
    ({}, {}),                                               # the dpi of the savefig.dpi setting
    ({"dpi": "figure"}, {}),
    ({"dpi": 100}, {"savefig.bbox": "tight"}),
    ({"dpi": 100}, {"savefig.facecolor": "red"}),
    ({"dpi": 100}, {"savefig.transparent": True}),
    ({"dpi": 100, "format": "svg"}, {}),
])
def test_any_other_save_goes_to_savefig(tmp_path, options, settings):
    """What only savefig does (cropping, another ground, Pillow options, another format)
    is left to savefig: the file is the one savefig writes."""
    fmt = options.get("format", "png")
    with matplotlib.rc_context(settings):
        assert png.save_options(_figure(), {"format": "png", **options}) is None
        output.save_figure(_figure(), tmp_path / f"ours.{fmt}", **options)
        _figure().savefig(tmp_path / f"theirs.{fmt}", **{"format": "png", **options})
    if fmt == "png":
        assert np.array_equal(_decoded(tmp_path / "ours.png"), _decoded(tmp_path / "theirs.png"))
    else:
        assert (tmp_path / "ours.svg").read_bytes()[:5] == b"<?xml"


def test_a_figure_of_another_canvas_goes_to_savefig(tmp_path):
    from matplotlib.backends.backend_svg import FigureCanvasSVG
    fig = Figure()
    FigureCanvasSVG(fig)
    fig.add_subplot().plot([0, 1])
    assert png.save_options(fig, {"format": "png", "dpi": 50}) is None
    assert png.save_options(object(), {"format": "png", "dpi": 50}) is None


def test_a_gui_canvas_built_on_agg_is_drawn_as_savefig_draws_it(tmp_path):
    """A canvas of a GUI backend on Agg (TkAgg, QtAgg...): the file is the Agg drawing, and the
    canvas's own draw (which would refresh a window) is not called, as with savefig."""
    class GuiCanvas(FigureCanvasAgg):
        refreshed = 0

        def draw(self):
            type(self).refreshed += 1
            super().draw()

    fig = _figure()
    GuiCanvas(fig)
    output.save_figure(fig, tmp_path / "ours.png", dpi=90, pil_kwargs={"compress_level": 1})
    assert GuiCanvas.refreshed == 0
    fig.savefig(tmp_path / "theirs.png", format="png", dpi=90)
    assert GuiCanvas.refreshed == 0
    assert np.array_equal(_decoded(tmp_path / "ours.png"), _decoded(tmp_path / "theirs.png"))


@pytest.mark.skipif(__import__("shutil").which("pngcheck") is None, reason="pngcheck not installed (apt-get install pngcheck)")
def test_pngcheck_finds_no_error(tmp_path):
    """An independent PNG checker (libpng's rules: chunk order, CRCs, zlib stream, filters)."""
    import subprocess
    output.save_figure(_figure(), tmp_path / "a.png", dpi=120, pil_kwargs={"compress_level": 1})
    (tmp_path / "b.png").write_bytes(png.encode_rgba(np.full((3, 2, 4), 7, np.uint8)))
    cp = subprocess.run(["pngcheck", "-v", str(tmp_path / "a.png"), str(tmp_path / "b.png")],
                        capture_output=True, text=True)
    assert cp.returncode == 0 and "No errors were detected in 2 of the 2 files" in cp.stdout, cp.stdout


def test_the_notebooks_figures_are_savefigs_pixels():
    import io
    from cosim.notebook import DPI, figure_png
    ours, theirs = io.BytesIO(figure_png(_figure())), io.BytesIO()
    _figure().savefig(theirs, format="png", dpi=DPI)
    assert ours.getvalue()[:8] == png.SIGNATURE
    theirs.seek(0)
    assert np.array_equal(_decoded(ours), _decoded(theirs))
