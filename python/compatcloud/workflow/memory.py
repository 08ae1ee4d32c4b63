"""Peak resident memory of a stage of work, as the studies record it.

On Linux the kernel keeps the process's peak resident set (``VmHWM`` in
``/proc/self/status``) and resets it to the current resident set when ``5`` is written
to ``/proc/self/clear_refs``: :class:`PeakResident` resets it on entry and reads it on
exit, so ``peak`` is the largest resident set the process had while the block ran
(everything the process holds, the interpreter and the arrays made before included;
the memory of the core's Rust allocations too, which Python's tracemalloc does not
see). Where that interface is missing (not Linux, a kernel that refuses the reset),
``peak`` is None: no figure rather than a wrong one. Threads share one process, so
blocks running at the same time in one process see each other's memory, and the
reset lowers what ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` reports afterwards.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["PeakResident", "peak_resident_bytes"]

_STATUS = Path("/proc/self/status")
_CLEAR_REFS = Path("/proc/self/clear_refs")


def peak_resident_bytes() -> int | None:
    """The process's peak resident set since the last reset (bytes), None if unknown."""
    try:
        for line in _STATUS.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _reset_peak() -> bool:
    try:
        _CLEAR_REFS.write_text("5")
    except OSError:
        return False
    return True


class PeakResident:
    """``with PeakResident() as memory: ...``, then ``memory.peak``: the process's peak
    resident set (bytes) while the block ran, None where it cannot be measured."""

    def __init__(self) -> None:
        self.peak: int | None = None
        self._measurable = False

    def __enter__(self) -> PeakResident:
        self._measurable = _reset_peak()
        return self

    def __exit__(self, *exc_info) -> None:
        self.peak = peak_resident_bytes() if self._measurable else None
