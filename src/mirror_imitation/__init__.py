"""mirror-imitation: a simulated iCub learns to imitate by association at a mirror.

The package reproduces the experiment of "Robot at the Mirror: Learning to
Imitate via Associating Self-supervised Models" (Lucny, Malinovska, Farkas,
ICANN 2023): a frozen image encoder F, a frozen posture VAE (encoder H,
decoder G) and a key-value memory read with attention.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mirror-imitation")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"

__all__ = ["__version__"]
