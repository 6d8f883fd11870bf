"""Every "needs the rl extra" message gives the one documented install (issue 26 sec. 2): torch's CPU
build first (`make rl`), never a bare `pip install -e '.[rl]'` that pulls torch's CUDA wheels."""

import pathlib
import re

from lmkf_gym.experiments.cli.args import RL_INSTALL_HINT

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_the_hint_names_make_rl_and_the_cpu_index():
    assert RL_INSTALL_HINT.startswith("make rl")
    assert "--index-url https://download.pytorch.org/whl/cpu" in RL_INSTALL_HINT
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^rl: ", makefile, re.M) and "TORCH_INDEX ?= https://download.pytorch.org/whl/cpu" in makefile


def test_every_rl_message_uses_the_hint():
    for path in (ROOT / "experiments").rglob("*.py"):
        text = path.read_text()
        for line in text.splitlines():
            if "needs the rl extra:" in line:
                assert "RL_INSTALL_HINT" in line, f"{path}: {line.strip()}"
        assert "pip install -e '.[rl]'" not in text or path.name == "args.py", path
