"""Peak resident memory of a block (the kernel's high-water mark, reset on entry)."""

from __future__ import annotations

import numpy as np
import pytest

from compatcloud.workflow.memory import PeakResident, peak_resident_bytes
from compatcloud.workflow.study import diffusion_run

MB = 2**20


def _measurable() -> bool:
    with PeakResident() as memory:
        pass
    return memory.peak is not None


needs_peak = pytest.mark.skipif(not _measurable(), reason="no resettable VmHWM here")


@needs_peak
def test_peak_sees_a_freed_allocation_and_forgets_it_on_the_next_block():
    with PeakResident() as before:
        pass
    with PeakResident() as big:
        block = np.ones(256 * MB // 8)
        del block
    with PeakResident() as after:
        pass
    assert big.peak - before.peak >= 200 * MB
    assert after.peak < big.peak - 200 * MB
    assert peak_resident_bytes() is not None


@needs_peak
def test_a_run_records_the_peak_of_every_stage():
    run = diffusion_run(16, method="corrected")
    assert set(run["peak_memory"]) == {"cloud", "defect", "correction", "solve"}
    assert all(v > 10 * MB for v in run["peak_memory"].values())
    assert run["peak_memory_bytes"] == max(run["peak_memory"].values())
    adapted = diffusion_run(16, method="adapted", tol=3.0)
    assert "adaptation" in adapted["peak_memory"]


def test_without_the_kernel_interface_the_peak_is_unknown(monkeypatch, tmp_path):
    from compatcloud.workflow import memory

    monkeypatch.setattr(memory, "_CLEAR_REFS", tmp_path / "missing" / "clear_refs")
    with PeakResident() as block:
        pass
    assert block.peak is None
    run = diffusion_run(12, method="uncorrected")
    assert run["peak_memory_bytes"] is None
