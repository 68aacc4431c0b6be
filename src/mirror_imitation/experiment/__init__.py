"""The experiment pipeline: configs, phase 1 (one per-frame step), phase 2, test sets, typed results.

:func:`mirror_imitation.experiment.pipeline.build` turns a config into the
parts of a run; the applications (``run``, and later studies and the live
mode) drive them.
"""
