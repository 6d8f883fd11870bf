"""Episode videos that cost one render per video frame, not one per control step.

Gymnasium's ``RecordVideo`` renders after every step; at 10 Hz control and about 67 ms of CPU a
frame (480x480, llvmpipe) a 2-episode ``evaluate --video`` took 14 minutes. :class:`TimeLapseVideo`
renders one frame every ``speedup`` control steps (plus the reset and the episode's last step)
and writes them at the env's ``render_fps``: the video plays ``speedup`` times faster than the
simulation, and recording costs ``speedup`` times fewer renders.
"""

from __future__ import annotations

from gymnasium.wrappers import RecordVideo


class TimeLapseVideo(RecordVideo):
    """``RecordVideo`` that renders every ``speedup``-th control step (``speedup=1``: every step,
    plain ``RecordVideo``). Other arguments as ``RecordVideo``'s."""

    def __init__(self, env, video_folder: str, *, speedup: int = 1, **kwargs):
        if int(speedup) != speedup or speedup < 1:
            raise ValueError(f"speedup must be an integer >= 1, got {speedup!r}")
        super().__init__(env, video_folder, **kwargs)
        self.speedup = int(speedup)
        self._steps = 0
        self._pending = False   # a step whose frame was skipped

    def reset(self, **kwargs):
        self._steps = 0
        self._pending = False
        return super().reset(**kwargs)

    def _capture_frame(self):
        # called by RecordVideo at each reset and after each step while recording
        if self._steps % self.speedup == 0:
            self._pending = False
            super()._capture_frame()
        else:
            self._pending = True

    def step(self, action):
        self._steps += 1
        obs, reward, terminated, truncated, info = super().step(action)
        if (terminated or truncated) and self._pending and self.recording:
            self._steps = 0          # the last frame of the episode is always drawn
            self._capture_frame()
        return obs, reward, terminated, truncated, info
