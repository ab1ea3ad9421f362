"""Episode videos without moviepy: Gymnasium's ``RecordVideo`` writing its mp4 files with
imageio-ffmpeg.

``gymnasium.wrappers.RecordVideo`` needs moviepy, which this package does not declare: moviepy
2.2 pins ``pillow<12`` and our dependencies bring pillow 13. This subclass keeps all of Gymnasium's
wrapper (episode/step triggers, ``video_length``, ``name_prefix``, file names
``<prefix>-episode-<k>.mp4``, fps from ``metadata["render_fps"]``) and replaces only the writer:
imageio with its bundled FFmpeg (``imageio-ffmpeg``), H.264 in yuv420p, one file written
atomically per recording::

    import gymnasium as gym
    from meshmimic_envs.envs.video import RecordVideo

    env = RecordVideo(gym.make("MeshMimic-CB2-v0", render_mode="rgb_array"), "videos",
                      episode_trigger=lambda k: k % 10 == 0)
"""

from __future__ import annotations

import os
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RecordVideo as GymRecordVideo

from meshmimic_envs.atomic import atomic_path


class RecordVideo(GymRecordVideo):
    """``gymnasium.wrappers.RecordVideo`` with an imageio-ffmpeg writer (no moviepy).

    Same arguments as Gymnasium's wrapper; ``disable_logger`` is kept for compatibility (FFmpeg's
    log is quiet either way) and ``quality`` is imageio's (0-10, default 7).

    Raises:
        ValueError: the env's ``render_mode`` gives no image (Gymnasium's check).
    """

    def __init__(
        self,
        env: gym.Env,
        video_folder: str | os.PathLike,
        episode_trigger: Callable[[int], bool] | None = None,
        step_trigger: Callable[[int], bool] | None = None,
        video_length: int = 0,
        name_prefix: str = "rl-video",
        fps: int | None = None,
        disable_logger: bool = True,
        gc_trigger: Callable[[int], bool] | None = lambda episode: True,
        *,
        quality: float = 7.0,
    ):
        try:
            super().__init__(
                env,
                str(video_folder),
                episode_trigger=episode_trigger,
                step_trigger=step_trigger,
                video_length=video_length,
                name_prefix=name_prefix,
                fps=fps,
                disable_logger=disable_logger,
                gc_trigger=gc_trigger,
            )
        except gym.error.DependencyNotInstalled:
            # Gymnasium checks for moviepy last, after the wrapper's state is set up; we do not
            # need it. Should a later Gymnasium check earlier, the state is missing: fail loudly.
            if not hasattr(self, "recorded_frames") or not hasattr(self, "frames_per_sec"):
                raise
        self.quality = float(quality)
        self.video_paths: list[str] = []
        """Every mp4 written so far, in order."""

    def stop_recording(self) -> None:
        """Write the frames recorded so far as ``<video_folder>/<name>.mp4`` (atomically), then
        reset the recording state as Gymnasium's wrapper does."""
        assert self.recording, "stop_recording was called, but no recording was started"
        if self.recorded_frames:
            try:
                import imageio.v2 as imageio
            except ImportError as exc:
                raise ImportError(
                    "RecordVideo writes mp4s with imageio and imageio-ffmpeg: pip install "
                    '"meshmimic-envs[viz]" (or imageio imageio-ffmpeg)'
                ) from exc

            path = os.path.join(self.video_folder, f"{self._video_name}.mp4")
            with atomic_path(path) as tmp:
                writer = imageio.get_writer(
                    str(tmp),
                    format="FFMPEG",
                    mode="I",
                    fps=self.frames_per_sec,
                    codec="libx264",
                    pixelformat="yuv420p",
                    quality=self.quality,
                    macro_block_size=2,  # yuv420p needs even sizes; no resize of 640 x 480
                    ffmpeg_log_level="error",
                )
                try:
                    for frame in self.recorded_frames:
                        writer.append_data(np.asarray(frame, dtype=np.uint8))
                finally:
                    writer.close()
            self.video_paths.append(path)
        else:
            gym.logger.warn("Ignored saving a video as there were zero frames to save.")
        self.recorded_frames = []
        self.recording = False
        self._video_name = None
        if self.gc_trigger and self.gc_trigger(self.episode_id):
            import gc

            gc.collect()
