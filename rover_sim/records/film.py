"""A run's film: rendered frames into the run's video and the log's camera images."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from rover_sim.records.video import VideoWriter

__all__ = ["RunFilm"]


class RunFilm:
    """Turns the renderer's frames into the run's video and the log's camera images.

    Each frame time gives one video frame with the chase view (left) beside the overhead
    view (right), and one JPEG per camera in ``run.mcap``.
    """

    CAMERAS = ("chase", "overhead")
    JPEG_QUALITY = 85
    #: Shadows and anti-aliasing double the cost of a frame on a CPU renderer; a run's film
    #: does without them so that rendering keeps up with the physics.
    RENDER_OPTIONS = {"shadows": False, "multisamples": 0}

    def __init__(self, path: Path, recorder: Any) -> None:
        self.path = path
        self.recorder = recorder
        self._pending: dict[str, np.ndarray] = {}
        self._video: Any = None

    def add(self, camera: str, time_s: float, rgb: np.ndarray) -> None:
        """Take one rendered (h, w, 3) uint8 frame of ``camera`` at simulated ``time_s``."""
        buffer = io.BytesIO()
        Image.fromarray(rgb).save(buffer, format="JPEG", quality=self.JPEG_QUALITY)
        self.recorder.add_image(camera, time_s, buffer.getvalue(), "jpeg")
        self._pending[camera] = rgb
        if len(self._pending) == len(self.CAMERAS):
            frame = np.hstack([self._pending[name] for name in self.CAMERAS])
            self._pending.clear()
            if self._video is None:
                self._video = VideoWriter(self.path, frame.shape[1], frame.shape[0])
            self._video.append(frame)

    def close(self) -> None:
        if self._video is not None:
            self._video.close()
