"""How the LMKF/* ids reach Gymnasium: ``import lmkf_gym.envs`` registers them, and
``gym.make("lmkf_gym.envs:LMKF/...")`` imports that module first, so it needs no import of ours.
A ``gymnasium.envs`` entry point would do nothing: Gymnasium 1.x reads no plug-in entry points
(measured below with a distribution that declares one)."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def _run(code: str, **kw) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                         timeout=180, **kw)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_make_with_the_module_prefix_needs_no_import_of_the_package():
    out = _run("""
        import sys
        import gymnasium as gym
        before = "LMKF/CarSlamNav-v0" in gym.registry, "lmkf_gym.envs" in sys.modules
        env = gym.make("lmkf_gym.envs:LMKF/CarSlamNav-v0", scenario="open_loop")
        env.reset(seed=0)
        env.close()
        print(before, "lmkf_gym.envs" in sys.modules, "LMKF/CarSensors-v0" in gym.registry)
    """)
    assert out == "(False, False) True True"


def test_gymnasium_registers_nothing_from_a_gymnasium_envs_entry_point(tmp_path):
    """A distribution on the path declares ``[gymnasium.envs]`` (the group older gym/gymnasium
    read): importlib.metadata sees it, Gymnasium does not load it, and its id stays unknown."""
    (tmp_path / "plugin_probe.py").write_text(textwrap.dedent("""
        import gymnasium as gym
        open(__file__ + ".loaded", "w").close()
        def register():
            gym.register(id="Probe/Plugin-v0", entry_point="gymnasium.envs.classic_control:CartPoleEnv")
    """))
    dist = tmp_path / "plugin_probe-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: plugin-probe\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[gymnasium.envs]\n__root__ = plugin_probe:register\n")
    out = _run("""
        import importlib.metadata as md
        import gymnasium as gym
        declared = [e.value for e in md.entry_points(group="gymnasium.envs") if e.name == "__root__"]
        try:
            gym.make("Probe/Plugin-v0")
            made = True
        except gym.error.Error:
            made = False
        print(declared, "Probe/Plugin-v0" in gym.registry, made)
    """, cwd=tmp_path, env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert out == "['plugin_probe:register'] False False"
    assert not (tmp_path / "plugin_probe.py.loaded").exists()
