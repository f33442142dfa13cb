"""The parts of a run that the time loop (sphmpi.solver.Simulation.run) delegates to.

- ``state``: the run's progress and recorded series (RunState).
- ``stepping``: the time step, the same for every method and scene (Stepper).
- ``recorder``: the wall probe every step, the series every output step, the summary.
- ``checkpointing``: what a checkpoint holds, when one is written, the resumed state.
- ``stability``: the instability detector (UnstableRun and its reasons).
- ``balance``: the work of each particle and the load balance's time windows.
"""
