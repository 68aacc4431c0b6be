"""Applications built on the experiment pipeline: the batch ``run`` (and, soon, studies and the live mode)."""
