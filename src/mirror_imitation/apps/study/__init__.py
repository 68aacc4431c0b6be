"""Parameter studies: a grid of run configs x seeds x conditions, recorded once and replayed per cell.

:mod:`~.spec` parses a study, :mod:`~.recording` keeps what cells share in a
content-addressed cache, :mod:`~.cells` replays one cell through the same
phase-1 step and phase-2 answer as ``run``, :mod:`~.backends` runs tasks on
local processes or Ray, :mod:`~.table` and :mod:`~.plots` report, and
:mod:`~.runner` ties them into ``mirror-imitation study``.
"""
