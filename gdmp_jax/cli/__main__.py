"""``python -m gdmp_jax.cli``: the ``gdmp`` command line."""

import sys

from gdmp_jax.cli import main

sys.exit(main())
