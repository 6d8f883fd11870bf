"""evaluate --video: one render per video frame (TimeLapseVideo), no false overwrite warning."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import lmkf_gym.envs  # noqa: F401  (registers the ids)
from lmkf_gym.experiments.navigation.video import TimeLapseVideo

pytest.importorskip("moviepy")


class _CountRenders(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.renders = 0

    def render(self):
        self.renders += 1
        return self.env.render()


def _record(tmp_path, speedup, steps):
    env = _CountRenders(gym.make("LMKF/CarNav-v0", scenario="open_loop", route_length_m=30.0,
                                 render_mode="rgb_array", render_width=64, render_height=64,
                                 max_episode_steps=steps))
    rec = TimeLapseVideo(env, str(tmp_path / "videos"), speedup=speedup, episode_trigger=lambda _e: True,
                         disable_logger=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rec.reset(seed=0)
        n = 0
        while True:
            n += 1
            *_, term, trunc, _ = rec.step(np.array([2.0, 0.0]))
            if term or trunc:
                break
        rec.close()
    return env.renders, n, [str(w.message) for w in caught]


@pytest.mark.parametrize("speedup, steps", [(5, 23), (5, 25), (1, 7)])
def test_one_render_per_video_frame_plus_the_first_and_last(tmp_path, speedup, steps):
    renders, n, caught = _record(tmp_path, speedup, steps)
    assert n == steps
    # the reset, every speedup-th step, and the last step when it is not one of them
    assert renders == 1 + steps // speedup + (steps % speedup != 0)
    assert list((tmp_path / "videos").glob("*.mp4"))
    assert not any("Overwriting" in m for m in caught)


def test_speedup_must_be_a_positive_integer(tmp_path):
    env = gym.make("LMKF/CarNav-v0", scenario="open_loop", render_mode="rgb_array")
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="speedup must be an integer >= 1"):
            TimeLapseVideo(env, str(tmp_path / "v"), speedup=bad)
    env.close()


def test_evaluate_video_writes_one_video_without_a_false_overwrite_warning(tmp_path):
    import json
    import os
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "lmkf_gym.experiments.cli", "evaluate", "--policy", "follower", "--episodes", "1",
         "--video", str(tmp_path / "videos"), "--world-kwargs", json.dumps({"route_length_m": 60, "n_corners": 3}),
         "--json"], capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Overwriting" not in out.stderr
    assert json.loads(out.stdout)["episodes"] == 1
    assert [p.name for p in (tmp_path / "videos").iterdir()] == ["lmkf_d0-episode-0.mp4"]
