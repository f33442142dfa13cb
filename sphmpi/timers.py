"""Seconds per phase of the time loop, charged lap by lap.

As LAMMPS's ``Timer::stamp``: a phase boundary is one call, :meth:`PhaseTimers.lap`,
which charges the time since the previous lap (or :meth:`PhaseTimers.mark`) to the
phase that just ended. Code between a lap and the next ``mark`` is charged to no
phase; the solver reports it as "other" (the loop's wall time minus the phases).
"""

from __future__ import annotations

from collections.abc import Iterable
from time import perf_counter


class PhaseTimers:
    """Accumulated seconds per phase name (``seconds``), this process, this rank."""

    def __init__(self, phases: Iterable[str]) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(phases, 0.0)
        self._last = perf_counter()

    def mark(self) -> None:
        """Start a lap here (the time since the last lap goes to no phase)."""
        self._last = perf_counter()

    def lap(self, phase: str) -> None:
        """Charge the time since the last lap or mark to ``phase`` [s]; start the next."""
        now = perf_counter()
        self.seconds[phase] += now - self._last
        self._last = now

    def reset(self) -> None:
        """Every phase back to 0 s, and a lap starts here."""
        for phase in self.seconds:
            self.seconds[phase] = 0.0
        self.mark()
