"""Applications built on the experiment pipeline: the batch ``run``, parameter studies (``study``), the live mode
(``live``) and ``bench``."""
