"""Applications built on the experiment pipeline, one package each: the batch ``run`` (and the results folder the
others share), parameter studies (``study``), the live mode (``live``), ``bench`` and ``export``; ``track`` (one
module) drives both the batch run and the live session."""
