"""The batch ``run`` into a results folder, and what it shares with the other applications.

Modules, one concept each: :mod:`.batch` (``run_experiment``: the checks
before a run, the run, resume), :mod:`.sinks` (what a run does besides
computing: progress bars, the folder's files, figures, metrics, the Rerun
log), :mod:`.folder` (the results folder ``run``, ``study``, ``live`` and
``track`` write into: file names, the new/non-empty check, the lock, the
resume hint), :mod:`.rerun_log` (the Rerun log of a batch or live run) and
:mod:`.rerun_bodies` (its three robots as 3-D bodies). This package imports
none of them, so ``study`` and ``live`` can use the folder without loading
the batch run.
"""
