"""``python -m experiments.cli``: the ``lmkf-gym`` command line."""

import sys

from lmkf_gym.experiments.cli import main

sys.exit(main())
