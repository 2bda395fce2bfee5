"""H.264 MP4 files from RGB frames, through the ffmpeg that imageio-ffmpeg bundles.

The files are H.264 in yuv420p with the index at the front (``+faststart``): the
combination that common players, browsers and slide software open. yuv420p stores colour
at half resolution in both directions, so frames must have an even width and height.

Playback rate and simulated rate are separate: frames rendered every half simulated second
(2 fps) and played at 10 fps make a 5x time-lapse.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import imageio_ffmpeg
import numpy as np

__all__ = [
    "DEFAULT_PLAYBACK_FPS",
    "VideoInfo",
    "VideoWriter",
    "read_pixel_format",
    "read_video_frames",
    "read_video_info",
]

#: Frames per second of playback.
DEFAULT_PLAYBACK_FPS = 10.0
#: x264 constant rate factor: 0 is lossless, 51 the worst; 23 is x264's own default.
DEFAULT_CRF = 23


class VideoInfo(NamedTuple):
    """What a video file holds: frame count, frame size in pixels, and the codec's name."""

    frames: int
    width: int
    height: int
    codec: str


class VideoWriter:
    """Writes RGB frames of one size to an H.264 MP4 file.

    ffmpeg starts with the first frame, so a writer that is closed without frames leaves
    no file (an MP4 with no frames is not a video players accept).

    Args:
        path: the output file; its folder must exist.
        width, height: frame size in pixels, both even (yuv420p needs that).
        fps: playback frames per second.
        crf: x264 quality, 0 (lossless) to 51 (worst).
        preset: x264 speed/size trade-off; ``veryfast`` keeps encoding well below the cost
            of rendering on a CPU, at a somewhat larger file.
    """

    def __init__(
        self,
        path: str | Path,
        width: int,
        height: int,
        *,
        fps: float = DEFAULT_PLAYBACK_FPS,
        crf: int = DEFAULT_CRF,
        preset: str = "veryfast",
    ) -> None:
        if width <= 0 or height <= 0 or width % 2 or height % 2:
            raise ValueError(
                f"video frames must have a positive, even width and height, got {width}x{height}"
            )
        if not fps > 0:
            raise ValueError(f"playback fps must be positive, got {fps}")
        if not 0 <= crf <= 51:
            raise ValueError(f"crf must be in [0, 51], got {crf}")
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        self.fps = float(fps)
        self.frames = 0
        self._crf, self._preset = int(crf), preset
        self._encoder: Any = None
        self._closed = False

    def _start(self) -> None:
        self._encoder = imageio_ffmpeg.write_frames(
            str(self.path),
            (self.width, self.height),
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            fps=self.fps,
            codec="libx264",
            # The size is already even: a block size of 2 stops imageio-ffmpeg rescaling
            # frames up to multiples of 16 (it would, for 360-pixel-high frames).
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-crf", str(self._crf), "-preset", self._preset, "-movflags", "+faststart"],
        )
        self._encoder.send(None)  # runs the generator to its first yield, which starts ffmpeg

    def append(self, rgb: np.ndarray) -> None:
        """Add one frame: (height, width, 3) uint8, row 0 at the top."""
        if self._closed:
            raise ValueError(f"{self.path} is closed")
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ValueError(
                f"expected a ({self.height}, {self.width}, 3) uint8 frame, got {rgb.shape} {rgb.dtype}"
            )
        if self._encoder is None:
            self._start()
        self._encoder.send(np.ascontiguousarray(rgb).tobytes())
        self.frames += 1

    def close(self) -> None:
        """Finish the file (waits for ffmpeg). Closing again does nothing."""
        if self._closed:
            return
        self._closed = True
        if self._encoder is not None:
            self._encoder.close()
            # imageio-ffmpeg logs rather than raises when ffmpeg dies at the end; check here.
            if not self.path.is_file() or self.path.stat().st_size == 0:
                raise OSError(f"ffmpeg wrote no video to {self.path}")

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def read_video_info(path: str | Path) -> VideoInfo:
    """Frame count (by decoding the whole file), frame size and codec (e.g. ``h264``) of a video."""
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    meta = _metadata(path)
    width, height = meta["size"]
    return VideoInfo(int(frames), int(width), int(height), str(meta["codec"]))


def read_pixel_format(path: str | Path) -> str:
    """The stored pixel format of a video, e.g. ``yuv420p``."""
    # ffmpeg reports e.g. "yuv420p(tv, progressive)"; the name is the part before any bracket.
    return str(_metadata(path)["pix_fmt"]).split("(")[0].strip()


def read_video_frames(path: str | Path) -> Iterator[np.ndarray]:
    """Each frame of a video as (height, width, 3) uint8 RGB, in order."""
    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    try:
        width, height = next(reader)["size"]
        for frame in reader:
            yield np.frombuffer(frame, dtype=np.uint8).reshape(height, width, 3)
    finally:
        reader.close()


def _metadata(path: str | Path) -> dict[str, Any]:
    reader = imageio_ffmpeg.read_frames(str(path))
    try:
        return dict(next(reader))
    finally:
        reader.close()
