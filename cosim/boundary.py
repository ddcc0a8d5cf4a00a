"""The input boundary: the one name rule, reading untrusted files, writing inside a folder.

Every name that comes from outside (an instance or component of a system file or an SSP
archive, a controller label, a figure file's stem, a source component) and every file that
is read from a path a user or an archive gave goes through this module, so that the rules
live in one place:

  * :func:`check_name` -- the **name rule**: 1 to :data:`NAME_MAX` characters, an ASCII
    letter first, then ASCII letters, digits, ``_``, ``-`` or spaces, not ending in a space
    (``plant``, ``motor 1``, ``afsmc-2``). Such a name holds no ``/``, ``\\``, ``.``, ``:``
    or control character, so it can never be read as a path, a drive or a hidden file, and
    it is a column-name prefix ``<name>.<variable>`` that splits at its first ``.``.
  * :func:`child` -- the only way a name becomes a file or folder inside ``folder``: the
    name (with an optional extension from a fixed set) must follow the name rule, and the
    joined path must resolve inside ``folder`` (ConfigError otherwise).
  * :func:`read_bytes` / :func:`read_text` -- read a file from outside: a regular file only
    (a FIFO, a device or a folder is refused before it is read, so ``/dev/zero`` or a named
    pipe can neither hang a command nor fill its memory), at most ``max_bytes``; text is
    UTF-8 (a byte-order mark is dropped), and a file in another encoding is refused naming
    the line of the first byte that is not UTF-8.
  * :func:`unique_keys` -- JSON objects without a key given twice.
  * :func:`decimal` -- a number written as text, by one syntax (no ``1_0``, no non-ASCII
    digits, finite).
  * :func:`check_regular_file` -- the same check for a file that a library opens itself
    (a zip archive).

Every refusal is a :class:`~cosim.errors.ConfigError` of one line that names the file or
the name and what is allowed; a quoted name is shortened to :data:`QUOTE_MAX` characters.
"""
from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path

from .errors import ConfigError

#: longest name (instance, component, controller label, figure stem)
NAME_MAX = 64
NAME_RULE = (f"1-{NAME_MAX} characters: an ASCII letter first, then ASCII letters, digits, '_', '-' "
             "or spaces, not ending in a space")
_NAME = re.compile(r"[A-Za-z](?:[A-Za-z0-9_ -]{0,%d}[A-Za-z0-9_-])?\Z" % (NAME_MAX - 2))
#: longest quotation of an offending text in a message
QUOTE_MAX = 80
#: extensions :func:`child` accepts after a name
EXTENSIONS = ("", ".png", ".csv", ".json", ".md", ".fmu", ".ssp", ".toml", ".txt")
#: largest system or scenario file (TOML or JSON)
MAX_SYSTEM_FILE_BYTES = 16 * 1024 * 1024
#: a number written as text (a table cell, a --set value, a sweep's grid): optional sign, ASCII
#: digits, optional fraction, optional exponent. Python's float() also reads ``1_0`` (as 10),
#: non-ASCII digits and surrounding blanks of any kind; this does not.
DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")


def quote(text, limit: int = QUOTE_MAX) -> str:
    """``repr(text)``, cut to ``limit`` characters with ``...`` and the full length."""
    r = repr(text)
    if len(r) <= limit:
        return r
    return f"{r[:limit]}... ({len(str(text))} characters)"


def is_name(name) -> bool:
    """True if ``name`` follows the name rule (:data:`NAME_RULE`)."""
    return isinstance(name, str) and _NAME.match(name) is not None


def check_name(name, what: str) -> str:
    """``name`` if it follows the name rule, else ConfigError ``<what> <name>: a name is ...``."""
    if not is_name(name):
        raise ConfigError(f"{what} {quote(name)}: a name is {NAME_RULE}")
    return name


def child(folder: str | Path, name: str, what: str, ext: str = "") -> Path:
    """``folder / (name + ext)`` for a ``name`` that follows the name rule and an extension of
    :data:`EXTENSIONS` (in any case); the path is checked to resolve inside ``folder``
    (ConfigError)."""
    if ext.lower() not in EXTENSIONS:
        raise ConfigError(f"{what} {quote(name + ext)}: the extension must be one of "
                          f"{', '.join(e for e in EXTENSIONS if e)}")
    check_name(name, what)
    folder = Path(folder)
    target = folder / f"{name}{ext}"
    root = folder.resolve()
    if os.path.commonpath([root, target.resolve()]) != str(root):
        raise ConfigError(f"{what} {quote(name)}: resolves outside its folder {folder}")
    return target


def child_file(folder: str | Path, filename: str, what: str, exts: tuple[str, ...]) -> Path:
    """:func:`child` of a file name ``<name>.<ext>`` (:func:`check_name_with_ext`)."""
    stem, ext = check_name_with_ext(filename, what, exts)
    return child(folder, stem, what, ext)


def check_name_with_ext(filename, what: str, exts: tuple[str, ...]) -> tuple[str, str]:
    """(stem, ext) of a plain file name ``stem.ext`` whose stem follows the name rule and whose
    extension (compared without case) is one of ``exts``; ConfigError otherwise."""
    if not isinstance(filename, str):
        raise ConfigError(f"{what} {quote(filename)}: must be a file name such as 'name{exts[0]}'")
    stem, dot, ext = filename.rpartition(".")
    if not dot or f".{ext.lower()}" not in exts or not is_name(stem):
        raise ConfigError(f"{what} {quote(filename)}: must be a plain file name <name>{'|'.join(exts)}, "
                          f"the name {NAME_RULE}")
    return stem, f".{ext}"


def decimal(text, what: str) -> float:
    """The finite number written as ``text`` (:data:`DECIMAL`, blanks around it allowed);
    ConfigError ``<what>: 'text' is not a number (...)`` otherwise."""
    t = str(text).strip(" \t")
    if re.fullmatch(r"[+-]?(?:inf|infinity|nan)", t, re.IGNORECASE):
        raise ConfigError(f"{what}: {quote(t)} is not finite")
    if not DECIMAL.match(t):
        raise ConfigError(f"{what}: {quote(t)} is not a number (digits with an optional sign, fraction and "
                          "exponent, such as 2, -0.5 or 1e-3)")
    v = float(t)
    if not math.isfinite(v):
        raise ConfigError(f"{what}: {quote(t)} is not finite")
    return v


def unique_keys(pairs: list) -> dict:
    """``object_pairs_hook`` of ``json.loads`` for untrusted JSON: an object with a key twice
    is refused (the last one would silently win)."""
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ConfigError(f"key {quote(k, 40)} appears twice in one object")
        out[k] = v
    return out


def check_numbers(data, where: str) -> None:
    """ConfigError naming the key path of the first integer in ``data`` (nested dicts and
    lists, as a TOML or JSON parser gives them) too large for a float (|n| >= 2**1024, which
    float() cannot convert: an OverflowError deep inside otherwise)."""
    stack = [(data, "")]
    while stack:
        node, at = stack.pop()
        if isinstance(node, dict):
            stack.extend((v, f"{at}.{k}" if at else str(k)) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{at}[{i}]") for i, v in enumerate(node))
        elif isinstance(node, int) and not isinstance(node, bool) and abs(node) >= 2 ** 1024:
            digits = str(node)
            raise ConfigError(f"{where}: {at[:80]} = {digits[:12]}... ({len(digits)} digits): a number too large "
                              "(a finite number is at most about 1.8e308)")


def shown_path(path) -> str:
    """``path`` as text for a message: whole up to 240 characters, else its start and end."""
    text = str(path)
    return text if len(text) <= 240 else f"{text[:120]}...{text[-80:]} ({len(text)} characters)"


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_regular_file(path: str | Path, what: str) -> Path:
    """``path`` if it is an existing regular file (links followed); ConfigError naming what it
    is otherwise (missing, a folder, a FIFO, a device). Nothing is opened."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise ConfigError(f"cannot read {what} {shown_path(path)}: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{what} {shown_path(path)} is {_kind(st.st_mode)}; a regular file is needed")
    return path


def read_bytes(path: str | Path, what: str, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` (ConfigError otherwise).

    The file is opened without blocking and checked on the open descriptor, so a FIFO put
    in its place after a check cannot hang the read."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise ConfigError(f"cannot read {what} {shown_path(path)}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{what} {shown_path(path)} is {_kind(st.st_mode)}; a regular file is needed")
        if st.st_size > max_bytes:
            raise ConfigError(f"{what} {shown_path(path)}: {st.st_size} bytes exceed the limit of {max_bytes} bytes")
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as e:
        raise ConfigError(f"cannot read {what} {shown_path(path)}: {e.strerror or e}") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise ConfigError(f"{what} {shown_path(path)}: more than {max_bytes} bytes")
    return data


def decode_utf8(data: bytes, where: str) -> str:
    """``data`` as UTF-8 text (a leading byte-order mark dropped); ConfigError naming the line
    and the encoding when it is not UTF-8 (a UTF-16 or Latin-1 file)."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = len(re.split(rb"\r\n|\r|\n", data[:e.start]))      # any of the three line ends
        hint = " (it looks like UTF-16)" if data[:2] in (b"\xff\xfe", b"\xfe\xff") or b"\0" in data[:64] else ""
        raise ConfigError(f"{where}:{line}: not UTF-8 text{hint}: byte 0x{data[e.start]:02x} at offset "
                          f"{e.start}; save the file as UTF-8") from None


def read_text(path: str | Path, what: str, max_bytes: int) -> str:
    """:func:`read_bytes` decoded by :func:`decode_utf8`."""
    return decode_utf8(read_bytes(path, what, max_bytes), f"{what} {shown_path(path)}")
