"""``mirror-imitation bench``: where the time of the experiment goes on this machine, and how far from the limit.

Modules, one concept each: :mod:`.config` (``BenchConfig``, what the bench
measures; the command's options come from it, so it imports nothing heavy),
:mod:`.limits` (the compute limit and an encoder's work), :mod:`.stages` (each
stage timed for every option), :mod:`.foci` (each focus's speed and mask IoU)
and :mod:`.runner` (``run_bench``: the stages in one process, the table and
the JSON file). This package imports none of them, so the parser stays light.
"""
