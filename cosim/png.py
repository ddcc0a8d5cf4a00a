"""PNG files of figures drawn on matplotlib's Agg canvas, encoded here instead of by Pillow.

Contract:

* ``encode_rgba(pixels, dpi=None, text=None, level=1)``: the bytes of a PNG file (8-bit
  RGBA, colour type 6, not interlaced) of ``pixels``, a ``(height, width, 4)`` uint8 array,
  with a ``pHYs`` chunk for ``dpi`` (pixels per metre, rounded, as Pillow writes it) and a
  ``tEXt`` chunk per entry of ``text`` (Latin-1 keys and values). Every row is filtered
  with the PNG filter "Up" (each byte less the byte above it, modulo 256; the first row
  unfiltered), then deflated by zlib at ``level``. Lossless: a PNG reader gives back
  ``pixels`` exactly.
* ``save_options(fig, options)``: ``(dpi, level)`` when a save of ``fig`` with the
  savefig keyword arguments ``options`` can be encoded here, else None: ``fig`` is drawn
  by an Agg canvas at a device pixel ratio of 1, ``options`` hold nothing but
  ``format="png"``, a number ``dpi`` and a ``pil_kwargs`` of ``compress_level`` alone
  (``level``; Pillow's default 6 without it), and
  matplotlib's ``savefig.*`` settings are their defaults (face and edge colour ``auto``,
  not transparent, no ``bbox`` cropping): then a save is the canvas's own drawing, encoded.
* ``figure_bytes(fig, dpi, level=1)`` draws ``fig`` at ``dpi`` and returns what
  ``fig.savefig(path, dpi=dpi, format="png", pil_kwargs={"compress_level": level})`` writes,
  pixel for pixel, with its metadata (``Software``, ``dpi``); ``write_figure(fig, path,
  dpi, level=1)`` writes it to ``path``. Call them where :func:`save_options` gave
  ``(dpi, level)``.

Why: Pillow chooses a filter per row by trying four of them on it; for a plot (a white
ground, thin lines) "Up" alone compresses as well (the files are the same size within a few
per cent), and encoding the paper's five figures took 55-73 ms of CPU with Pillow, about an
eighth of drawing them, and takes 21-24 ms here (benchmarks/results/figure_cost.md).
"""
from __future__ import annotations

import struct
import sys
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: the PNG filter type "Up" (PNG specification, 9.2)
FILTER_UP = 2
#: rows are filtered and deflated in blocks of about this many bytes
BLOCK_BYTES = 1 << 20
#: the savefig options a save may carry and still be encoded here
_OPTIONS = {"format", "dpi", "pil_kwargs"}
#: matplotlib's savefig settings under which a save is the canvas's drawing as it is
_DEFAULT_SAVE_SETTINGS = {"savefig.facecolor": "auto", "savefig.edgecolor": "auto", "savefig.transparent": False}


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_rgba(pixels: np.ndarray, dpi: float | None = None, text: Mapping[str, str] | None = None,
                level: int = 1) -> bytes:
    """The PNG file of the ``(height, width, 4)`` uint8 array ``pixels`` (see the module
    docstring)."""
    pixels = np.asarray(pixels)
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 4 or 0 in pixels.shape:
        raise ValueError(f"PNG pixels: a (height, width, 4) uint8 array is needed, not {pixels.dtype} {pixels.shape}")
    height, width, _ = pixels.shape
    rows = pixels.reshape(height, 4 * width)
    parts = [SIGNATURE, _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0))]
    for key, value in (text or {}).items():
        parts.append(_chunk(b"tEXt", key.encode("latin-1") + b"\0" + value.encode("latin-1")))
    if dpi is not None:
        per_metre = int(dpi / 0.0254 + 0.5)
        parts.append(_chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)))
    # filtered and deflated a block of rows at a time: a large image is never copied whole
    deflate = zlib.compressobj(level)
    block = max(1, BLOCK_BYTES // (4 * width + 1))
    data = []
    for top in range(0, height, block):
        bottom = min(height, top + block)
        filtered = np.empty((bottom - top, 4 * width + 1), dtype=np.uint8)
        filtered[:, 0] = FILTER_UP
        first = top
        if top == 0:                                            # the image's first row: unfiltered
            filtered[0, 0] = 0
            filtered[0, 1:] = rows[0]
            first = 1
        np.subtract(rows[first:bottom], rows[first - 1:bottom - 1], out=filtered[first - top:, 1:])  # modulo 256
        data.append(deflate.compress(filtered.tobytes()))
    data.append(deflate.flush())
    parts += [_chunk(b"IDAT", b"".join(data)), _chunk(b"IEND", b"")]
    return b"".join(parts)


def save_options(fig, options: Mapping) -> tuple[float, int] | None:
    """``(dpi, zlib level)`` when a save of ``fig`` with the savefig keyword arguments
    ``options`` is encoded here, else None (see the module docstring)."""
    agg = sys.modules.get("matplotlib.backends.backend_agg")    # loaded wherever an Agg canvas exists
    canvas = getattr(fig, "canvas", None)
    if agg is None or not isinstance(canvas, agg.FigureCanvasAgg) or getattr(canvas, "device_pixel_ratio", 1) != 1:
        return None
    import matplotlib
    if set(options) - _OPTIONS or options.get("format", "png") != "png":
        return None
    dpi, pil = options.get("dpi"), options.get("pil_kwargs") or {}
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float)) or not dpi > 0 or set(pil) - {"compress_level"}:
        return None
    level = pil.get("compress_level", 6)
    if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level <= 9:
        return None
    rc = matplotlib.rcParams
    if any(rc[k] != v for k, v in _DEFAULT_SAVE_SETTINGS.items()) or rc["savefig.bbox"] not in (None, "standard"):
        return None
    return float(dpi), level


def figure_bytes(fig, dpi: float, level: int = 1) -> bytes:
    """The PNG file, as bytes, of ``fig`` drawn at ``dpi``, as savefig writes it (see the
    module docstring; call it where :func:`save_options` gave ``(dpi, level)``)."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    before = fig.dpi
    if dpi != before:
        fig.dpi = dpi                           # as savefig: drawn at the file's dpi, then restored
    try:
        # the Agg drawing itself, as savefig does: a GUI canvas built on Agg is not refreshed
        FigureCanvasAgg.draw(fig.canvas)
        return encode_rgba(np.asarray(fig.canvas.buffer_rgba()), dpi=dpi,
                           text={"Software": f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"},
                           level=level)
    finally:
        if fig.dpi != before:
            fig.dpi = before


def write_figure(fig, path: str | Path, dpi: float, level: int = 1) -> None:
    """:func:`figure_bytes` written to ``path``."""
    Path(path).write_bytes(figure_bytes(fig, dpi, level))
