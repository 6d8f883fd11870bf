"""The distribution installs one import name, ``lmkf_gym``, and every sub-package of the
repository's top-level folders is listed in pyproject.toml (a folder left out would be missing
from a wheel and from the editable install)."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FOLDERS = ("models", "lmkf", "envs", "agents", "experiments")


def _pyproject():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        return tomllib.load(f)


def test_every_sub_package_folder_is_listed_under_the_lmkf_gym_namespace():
    cfg = _pyproject()["tool"]["setuptools"]
    assert cfg["package-dir"] == {f"lmkf_gym.{f}": f for f in FOLDERS}
    found = set()
    for folder in FOLDERS:
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            if "__init__.py" in filenames:
                found.add("lmkf_gym." + os.path.relpath(dirpath, ROOT).replace(os.sep, "."))
    assert found == set(cfg["packages"])


def test_no_generic_top_level_import_name_from_another_folder(tmp_path):
    """Run from a folder that has its own ``envs/``: the README's ids still resolve, and the
    bare names are not importable from the installed distribution."""
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "__init__.py").write_text("")
    code = ("import importlib.util, gymnasium as gym, lmkf_gym.envs\n"
            "gym.make('LMKF/CarSensors-v0', scenario='open_loop').close()\n"
            "import envs; assert envs.__file__.startswith(%r), envs.__file__\n"
            "print([n for n in ('models', 'lmkf', 'agents', 'experiments') "
            "if importlib.util.find_spec(n) is not None])" % str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
