"""What a run reuses of the FMUs it loaded before (cosim/fmu_loader.py), and that it never
serves stale content: the extraction kept per content hash (``extract_fmu``) and the
modelDescription read once per content (``ModelInfo.read``). Each test has its own
extraction cache folder (``$COSIM_EXTRACT_CACHE``)."""
from __future__ import annotations

import os
import shutil
import zipfile
from pathlib import Path

import pytest

from cosim.fmu_loader import (FmuInstance, ModelInfo, extract_cache_dir, extract_fmu, safe_extract,
                              sha256_of)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "xcache"
    monkeypatch.setenv("COSIM_EXTRACT_CACHE", str(folder))
    return folder


def tree(folder: Path) -> dict:
    """relative path -> bytes of every file below ``folder``."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def with_resource(src: Path, dest: Path, name: str, text: str) -> Path:
    """A copy of the FMU ``src`` with one more file in resources/ (another content)."""
    shutil.copyfile(src, dest)
    with zipfile.ZipFile(dest, "a") as zf:
        zf.writestr(f"resources/{name}", text)
    return dest


def test_cached_extraction_is_the_archive(cache, tmp_path, fmu_path):
    fmu = fmu_path("PID")
    ref, a, b = tmp_path / "ref", tmp_path / "a", tmp_path / "b"
    for d in (ref, a, b):
        d.mkdir()
    safe_extract(fmu, ref)
    extract_fmu(fmu, a, sha256_of(fmu))                 # made in the cache, then copied
    assert (cache / sha256_of(fmu)).is_dir()
    extract_fmu(fmu, b, sha256_of(fmu))                 # copied from the cache
    assert tree(a) == tree(ref) == tree(b) and len(tree(ref)) > 10
    (a / "resources" / "written.txt").write_text("an FMU may write into its folder")
    c = tmp_path / "c"
    c.mkdir()
    extract_fmu(fmu, c, sha256_of(fmu))                 # nothing an instance writes reaches the cache
    assert tree(c) == tree(ref)


def test_a_changed_fmu_at_the_same_path_is_extracted_anew(cache, tmp_path, fmu_path):
    """A rebuilt FMU (or another user FMU under the same name) has another content: another
    entry, and the instance gets the new files."""
    fmu = tmp_path / "Model.fmu"
    with_resource(fmu_path("PID"), fmu, "note.txt", "first build")
    one = tmp_path / "one"
    one.mkdir()
    extract_fmu(fmu, one, sha256_of(fmu))
    with_resource(fmu_path("PID"), fmu, "note.txt", "second build, same size!")
    two = tmp_path / "two"
    two.mkdir()
    extract_fmu(fmu, two, sha256_of(fmu))
    assert (one / "resources" / "note.txt").read_text() == "first build"
    assert (two / "resources" / "note.txt").read_text() == "second build, same size!"
    assert len([e for e in cache.iterdir() if not e.name.startswith(".")]) == 2


def test_an_entry_changed_in_the_cache_is_made_again(cache, tmp_path, fmu_path):
    fmu = fmu_path("SMC")
    digest = sha256_of(fmu)
    first = tmp_path / "first"
    first.mkdir()
    extract_fmu(fmu, first, digest)
    victim = cache / digest / "modelDescription.xml"
    victim.write_text(victim.read_text().replace("SMC", "XYZ"))     # edited in place
    again = tmp_path / "again"
    again.mkdir()
    extract_fmu(fmu, again, digest)
    assert (again / "modelDescription.xml").read_bytes() == (first / "modelDescription.xml").read_bytes()
    assert "XYZ" not in (cache / digest / "modelDescription.xml").read_text()
    (cache / digest / "binaries").rename(cache / digest / "gone")   # a file missing: made again too
    third = tmp_path / "third"
    third.mkdir()
    extract_fmu(fmu, third, digest)
    assert tree(third) == tree(first)


def test_no_cache_when_switched_off_or_unsafe(tmp_path, monkeypatch, fmu_path):
    monkeypatch.setenv("COSIM_EXTRACT_CACHE", "0")
    assert extract_cache_dir() is None
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)                         # writable by others: not used
    monkeypatch.setenv("COSIM_EXTRACT_CACHE", str(shared))
    assert extract_cache_dir() is None
    out = tmp_path / "out"
    out.mkdir()
    fmu = fmu_path("PID")
    extract_fmu(fmu, out, sha256_of(fmu))       # extracted directly
    assert list(shared.iterdir()) == [] and (out / "modelDescription.xml").is_file()


def test_instances_run_from_the_cache_and_keep_private_folders(cache, fmu_path):
    info = ModelInfo.read(fmu_path("PID"))
    a, b = FmuInstance("a", info), FmuInstance("b", info)
    try:
        assert a.unzip_dir != b.unzip_dir and (cache / info.sha256).is_dir()
        for inst in (a, b):
            inst.instantiate(0.0, 1.0)
            inst.enter_initialization()
            inst.exit_initialization()
            inst.do_step(0.0, 1e-3)
            assert len(inst.get_outputs()) == len(info.outputs)
    finally:
        a.close()
        b.close()
    assert not os.path.exists(a.unzip_dir) and (cache / info.sha256).is_dir()


def test_model_info_follows_the_content_of_a_path(tmp_path, fmu_path):
    """Read once per content: the same file is not parsed again, a new content at the
    same path is (and its hash is the file's)."""
    fmu = tmp_path / "controller.fmu"
    shutil.copyfile(fmu_path("SMC"), fmu)
    first = ModelInfo.read(fmu)
    assert ModelInfo.read(fmu).description is first.description       # not parsed again
    shutil.copyfile(fmu_path("PID"), fmu)
    second = ModelInfo.read(fmu)
    assert (first.model_name, second.model_name) == ("SMC", "PID")
    assert second.sha256 == sha256_of(fmu) != first.sha256
    other = tmp_path / "other.fmu"
    shutil.copyfile(fmu, other)
    assert ModelInfo.read(other).path == other
