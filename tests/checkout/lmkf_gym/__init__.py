"""``lmkf_gym`` resolved to the checkout that holds this file, without an install.

The installed distribution maps ``lmkf_gym.<pkg>`` to the repository's top-level folders
(pyproject.toml, ``[tool.setuptools.package-dir]``). With this folder on ``sys.path`` (or
``PYTHONPATH=<checkout>/tests/checkout``), ``import lmkf_gym.envs`` reads ``<checkout>/envs``
whatever checkout the environment has installed: the tests use it so that they always test the
code beside them (a second worktree, a CI clone), and so can a benchmark run in two checkouts.
"""

import os as _os

__path__ = [_os.path.dirname(_os.path.dirname(_os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))))]
