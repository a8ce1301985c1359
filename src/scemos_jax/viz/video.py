"""Write RGB frames to an MP4 (imageio-ffmpeg, H.264) or a GIF (imageio's pillow plugin), atomically."""

from __future__ import annotations

import os

import numpy as np

from scemos_jax.errors import ScemosError
from scemos_jax.io_utils import atomic_path

VIDEO_SUFFIXES = (".mp4", ".gif")
# imageio-ffmpeg starts ffmpeg with preexec_fn=os.setpgrp (so that Ctrl-C spares it), which runs
# Python in a child forked from this multithreaded (JAX) process, and JAX warns on every video.
# Without it the start is a plain spawn; Ctrl-C then stops ffmpeg too, and the partial file is removed.
_NO_PREEXEC = ("IMAGEIO_FFMPEG_NO_PREVENT_SIGINT", "1")


class VideoWriter:
    """with VideoWriter("out.mp4", fps=30) as v: v.append(frame)  # frame (H, W, 3) uint8

    Frames go to a temporary sibling file that replaces `path` only when the block succeeds. MP4
    frames must have even sides (yuv420p); sizes that are multiples of 16 avoid ffmpeg rescaling.
    """

    def __init__(self, path: str, fps: float):
        self.path = os.path.abspath(os.fspath(path))
        self.suffix = os.path.splitext(self.path)[1].lower()
        if self.suffix not in VIDEO_SUFFIXES:
            raise ScemosError(f"{path}: unsupported video type {self.suffix or '(none)'}; use .mp4 or .gif")
        if not fps > 0:
            raise ScemosError(f"{path}: fps must be positive, got {fps}")
        self.fps = float(fps)
        self.frames = 0
        self._target = None   # the atomic_path context: its temporary file replaces `path` on success
        self._tmp = None
        self._writer = None

    def __enter__(self) -> "VideoWriter":
        import imageio.v2 as imageio

        self._target = atomic_path(self.path)
        self._tmp = self._target.__enter__()
        if self.suffix == ".mp4":
            os.environ.setdefault(*_NO_PREEXEC)
            self._writer = imageio.get_writer(self._tmp, format="FFMPEG", mode="I", fps=self.fps,
                                              codec="libx264", pixelformat="yuv420p", quality=7,
                                              macro_block_size=16, ffmpeg_log_level="error")
        else:
            # GIF frame durations are in milliseconds; loop=0 repeats forever.
            self._writer = imageio.get_writer(self._tmp, format="GIF", mode="I",
                                              duration=1000.0 / self.fps, loop=0)
        return self

    def append(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise ScemosError(f"video frames must be (H, W, 3) uint8, got {frame.dtype} {frame.shape}")
        self._writer.append_data(frame)
        self.frames += 1

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            self._writer.close()
            if exc_type is None and self.frames == 0:
                raise ScemosError(f"{self.path}: no frames to write")
        except BaseException as e:
            self._target.__exit__(type(e), e, e.__traceback__)
            raise
        self._target.__exit__(exc_type, exc, tb)
        return False
