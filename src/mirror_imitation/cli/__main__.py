"""``python -m mirror_imitation.cli``: the ``mirror-imitation`` command."""

import sys

from mirror_imitation.cli import main

sys.exit(main())
