"""MuJoCo's OpenGL backend chosen before mujoco is imported (models.gl_backend).

The end-to-end checks run in subprocesses with MUJOCO_GL, PYOPENGL_PLATFORM and DISPLAY unset
(the tests' conftest sets MUJOCO_GL for this process, and MuJoCo reads it once per process).
"""

import ast
import os
import pathlib
import subprocess
import sys
import textwrap

import pytest

from lmkf_gym.models import gl_backend
from lmkf_gym.models.gl_backend import choose

ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = ("models", "lmkf", "envs", "agents", "experiments")


def _run(code: str, timeout=300):
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run([sys.executable, "-W", "ignore", "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=timeout)


def _loads_only(*backends):
    return lambda names: any(names == gl_backend.LIBRARIES[b] for b in backends)


def test_choice_egl_first_then_osmesa_then_none():
    assert choose({}, loads=_loads_only("egl", "osmesa")) == ("egl", "probed")
    assert choose({}, loads=_loads_only("osmesa")) == ("osmesa", "probed")
    assert choose({}, loads=_loads_only()) == (None, "none")


def test_choice_respects_the_user():
    assert choose({"MUJOCO_GL": "GLFW"}, loads=_loads_only("egl")) == ("glfw", "user")
    assert choose({"MUJOCO_GL": "osmesa"}, loads=_loads_only()) == ("osmesa", "user")
    # PYOPENGL_PLATFORM alone names the backend, when its library loads
    assert choose({"PYOPENGL_PLATFORM": "osmesa"}, loads=_loads_only("egl", "osmesa")) == ("osmesa", "user")
    assert choose({"PYOPENGL_PLATFORM": "osmesa"}, loads=_loads_only("egl")) == (None, "none")
    assert choose({}, system="Darwin", loads=_loads_only()) == (None, "platform")


def test_unset_mujoco_gl_renders_and_passes_check_env():
    if choose({})[0] is None:
        pytest.skip("neither libEGL nor libOSMesa loads here")
    out = _run("""
        import os
        import gymnasium as gym
        from gymnasium.utils.env_checker import check_env
        import lmkf_gym.envs
        for env_id in lmkf_gym.envs.ENV_IDS:   # each renders once in check_env
            check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)
        env = gym.make("LMKF/CarSensors-v0", render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        print(os.environ["MUJOCO_GL"], os.environ["PYOPENGL_PLATFORM"], frame.shape, float(frame.std()))
    """)
    assert out.returncode == 0, out.stderr[-2000:]
    backend, platform, *_, std = out.stdout.split()
    assert backend == platform and backend in ("egl", "osmesa")
    assert float(std) > 5.0  # a drawn scene, not a blank buffer


def test_no_gl_library_gives_one_clear_error_at_render_time():
    out = _run("""
        import ctypes
        real = ctypes.CDLL
        def fake(name, *a, **k):  # this machine without libEGL and libOSMesa
            if "EGL" in str(name) or "OSMesa" in str(name):
                raise OSError(name)
            return real(name, *a, **k)
        ctypes.CDLL = fake
        import gymnasium as gym
        import lmkf_gym.envs
        from lmkf_gym.models.gl_backend import RenderingUnavailable
        env = gym.make("LMKF/CarSensors-v0", render_mode="rgb_array")
        env.reset(seed=0)
        env.step(env.action_space.sample())  # simulation works without GL
        for _ in range(2):  # a second attempt must not abort either
            try:
                env.render()
            except RenderingUnavailable as exc:
                print(exc)
    """)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert len(lines) == 2 and lines[0] == lines[1]
    for needle in ("libEGL.so.1", "apt-get install libegl1 libegl-mesa0", "apt-get install libosmesa6"):
        assert needle in lines[0]


def test_mujoco_imported_first_without_display_says_so():
    out = _run("""
        import mujoco
        import gymnasium as gym
        import lmkf_gym.envs
        from lmkf_gym.models.gl_backend import RenderingUnavailable
        env = gym.make("LMKF/CarSensors-v0", render_mode="rgb_array")
        env.reset(seed=0)
        try:
            env.render()
        except RenderingUnavailable as exc:
            print(exc)
    """)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "mujoco was imported before lmkf_gym" in out.stdout and "MUJOCO_GL=egl" in out.stdout


def _imports(path: pathlib.Path) -> set:
    """The modules ``path`` imports at its top level (a function's imports run later, when the
    package that called it has chosen the backend)."""
    tree = ast.parse(path.read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    top += [n for block in tree.body if isinstance(block, (ast.If, ast.Try))
            for n in ast.walk(block) if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {a.name for n in top if isinstance(n, ast.Import) for a in n.names}
    return names | {n.module for n in top if isinstance(n, ast.ImportFrom) and n.module}


def _first_imports_of_mujoco():
    """The modules whose import can be the process's first import of mujoco: every module that
    imports it, except that a package whose ``__init__`` imports gl_backend stands for all its
    modules (a submodule's import runs the package's ``__init__`` first)."""
    found = set()
    for pkg in PACKAGES:
        covered = "lmkf_gym.models.gl_backend" in _imports(ROOT / pkg / "__init__.py") or (
            pkg == "models" and "lmkf_gym.models" in _imports(ROOT / pkg / "__init__.py"))
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if any(n == "mujoco" or n.startswith("mujoco.") for n in _imports(path)):
                parts = path.relative_to(ROOT).with_suffix("").parts
                found.add(f"lmkf_gym.{pkg}" if covered else ".".join(("lmkf_gym",) + parts))
    return sorted(found)


def test_every_module_that_imports_mujoco_chooses_the_backend_first():
    modules = _first_imports_of_mujoco()
    assert {"lmkf_gym.models", "lmkf_gym.envs"} <= set(modules)
    # one process per module: the first import of mujoco is what is checked
    procs = {m: subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import importlib, os, sys
            class Spy:
                def find_spec(self, name, path=None, target=None):
                    if name == "mujoco":
                        print("MUJOCO_GL at import:", os.environ.get("MUJOCO_GL"), flush=True)
                        sys.meta_path.remove(self)
                    return None
            sys.meta_path.insert(0, Spy())
            importlib.import_module({m!r})
        """)], env={k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for m in modules}
    expected = choose({})[0]
    for m, p in procs.items():
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, (m, err[-2000:])
        assert out.strip() == f"MUJOCO_GL at import: {expected}", m


def test_a_context_that_cannot_be_created_gives_the_same_clear_error(monkeypatch):
    import mujoco

    from lmkf_gym.envs import render
    from lmkf_gym.models.gl_backend import RenderingUnavailable

    def fail(*_a, **_k):   # what mujoco.egl raises with libEGL present but no EGL vendor
        raise ImportError("Cannot initialize a EGL device display.")

    monkeypatch.setattr(mujoco, "Renderer", fail)
    with pytest.raises(RenderingUnavailable, match="Cannot initialize a EGL device display.*apt-get install libegl1"):
        render.open_renderer(None, 64, 64)
