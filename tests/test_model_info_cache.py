"""What a run reuses of the FMUs it read before (cosim/fmu_loader.py), and that it never
serves stale content: the modelDescription is parsed once per content (``ModelInfo.read``)."""
from __future__ import annotations

import shutil

from cosim.fmu_loader import ModelInfo, sha256_of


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
