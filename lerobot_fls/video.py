"""Rollout videos: frames a person can read, and MP4 writing with PyAV (H.264)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import av
import numpy as np
from PIL import Image, ImageDraw, ImageFont

LABEL_HEIGHT_PX = 20


def labelled_side_by_side(left: np.ndarray, right: np.ndarray, label: str) -> np.ndarray:
    """``left`` and ``right`` (H, W, 3) uint8 side by side under a strip with ``label``: (H + 20, 2W, 3)."""
    height, width = left.shape[:2]
    frame = Image.new("RGB", (2 * width, height + LABEL_HEIGHT_PX))
    frame.paste(Image.fromarray(left), (0, LABEL_HEIGHT_PX))
    frame.paste(Image.fromarray(right), (width, LABEL_HEIGHT_PX))
    ImageDraw.Draw(frame).text((6, 3), label, fill=(255, 255, 255), font=ImageFont.load_default(size=14))
    return np.asarray(frame)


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
