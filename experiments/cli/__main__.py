"""``python -m experiments.cli``: the ``lmkf-gym`` command line."""

import sys

from experiments.cli import main

sys.exit(main())
