"""MP4 writing with PyAV (H.264), for rollout videos."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import av
import numpy as np


def write_mp4(path: str | Path, frames: Sequence[np.ndarray], fps: int) -> Path:
    """Write RGB frames, each (H, W, 3) uint8 of one size, as an H.264 MP4 at ``fps`` frames per second.

    Odd sizes are padded by one pixel (yuv420p needs even sizes). Returns the path written.
    """
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = frames[0].shape[:2]
    even_h, even_w = height + height % 2, width + width % 2
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = even_w, even_h, "yuv420p"
        for frame in frames:
            if frame.shape != (height, width, 3) or frame.dtype != np.uint8:
                raise ValueError(
                    f"frame of shape {frame.shape} {frame.dtype}, expected {(height, width, 3)} uint8"
                )
            padded = np.pad(frame, ((0, even_h - height), (0, even_w - width), (0, 0)), mode="edge")
            container.mux(stream.encode(av.VideoFrame.from_ndarray(padded, format="rgb24")))
        container.mux(stream.encode())
    return path
