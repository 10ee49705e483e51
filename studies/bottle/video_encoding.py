"""Writing the stimuli's videos: animated GIF, H.264 MP4 or a folder of PNG frames.

``gif``: an animated GIF ``<name>.gif`` (Pillow, fast octree quantisation; a GIF stores
hundredths of a second). ``mp4``: H.264 in an MP4 container, ``<name>.mp4``, yuv420p, frames
padded white to even sizes, written with imageio-ffmpeg's bundled ffmpeg: what every browser
plays. ``frames``: a folder ``<name>/`` of PNG frames with ``durations.csv``. In each, every
frame shows for 1/fps s and the last for its hold time.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from howwhy.studies.run import atomic

# imageio-ffmpeg starts ffmpeg in a process group of its own through a preexec_fn, which runs
# Python in a fork of this multithreaded process (JAX warns of a deadlock); without it the
# child is forked and exec'd at once, and Ctrl-C stops ffmpeg with the run.
os.environ.setdefault("IMAGEIO_FFMPEG_NO_PREVENT_SIGINT", "1")

VIDEO_FPS = 30
VIDEO_FORMATS = ("gif", "mp4", "frames")


def write_png(path: Path, image: np.ndarray) -> None:
    atomic.write_atomically(path, lambda tmp: Image.fromarray(image).save(tmp, "PNG"))


def write_video(
    frames: Sequence[np.ndarray], path: Path, video_format: str, fps: int, hold: float
) -> Path:
    """An animated GIF ``path``.gif, an H.264 MP4 ``path``.mp4, or a folder ``path`` of PNG
    frames plus ``durations.csv``.

    Every frame shows for 1/fps s, the last for ``hold`` s.
    """
    if video_format == "mp4":
        return _write_mp4(frames, path.with_suffix(".mp4"), fps, hold)
    durations = _frame_milliseconds(len(frames), video_format, fps, hold)
    if video_format == "frames":
        rows = []
        for index, (frame, duration) in enumerate(zip(frames, durations, strict=True)):
            write_png(path / f"frame_{index:04d}.png", frame)
            rows.append({"frame": f"frame_{index:04d}.png", "milliseconds": duration})
        atomic.write_csv(path / "durations.csv", rows, ["frame", "milliseconds"])
        return path
    if video_format != "gif":
        raise ValueError(f"video format {video_format!r} is not one of {', '.join(VIDEO_FORMATS)}")
    # Fast octree quantisation: the default median cut takes most of the stimuli's time.
    images = [
        Image.fromarray(f).quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        for f in frames
    ]
    target = path.with_suffix(".gif")
    atomic.write_atomically(
        target,
        lambda tmp: images[0].save(
            tmp, "GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
        ),
    )
    return target


def _frame_milliseconds(count: int, video_format: str, fps: int, hold: float) -> list[int]:
    """How long each of ``count`` frames shows in a GIF or a frame folder; a GIF stores
    hundredths of a second (Pillow truncates the rest), so its times are rounded to them."""
    step = 10 if video_format == "gif" else 1
    return [step * round(1000 / fps / step)] * (count - 1) + [step * round(1000 * hold / step)]


def _mp4_frames(count: int, fps: int, hold: float) -> int:
    """How many frames the MP4 of ``count`` frames holds: the last repeats for ``hold`` s."""
    return count + max(1, round(hold * fps)) - 1


def video_seconds(count: int, video_format: str, fps: int, hold: float) -> float:
    """How long ``write_video``'s video of ``count`` frames plays, in seconds."""
    if video_format == "mp4":
        return _mp4_frames(count, fps, hold) / fps
    return sum(_frame_milliseconds(count, video_format, fps, hold)) / 1000


def _even(frame: np.ndarray, height: int, width: int) -> np.ndarray:
    """``frame`` padded white at the bottom and right to ``height`` x ``width``."""
    padded = np.full((height, width, 3), 255, np.uint8)
    padded[: frame.shape[0], : frame.shape[1]] = frame
    return padded


def _write_mp4(frames: Sequence[np.ndarray], target: Path, fps: int, hold: float) -> Path:
    """H.264 (libx264, yuv420p) MP4 through imageio-ffmpeg: yuv420p needs even sizes, so the
    frames are padded white to the largest even size; the last frame repeats for ``hold`` s."""
    # 8-16 ms of `howwhy bottle --help`'s 130 (bottle.options imports this module): MP4 only
    import imageio_ffmpeg

    height = max(f.shape[0] for f in frames)
    width = max(f.shape[1] for f in frames)
    height, width = height + height % 2, width + width % 2
    held = _mp4_frames(len(frames), fps, hold) - len(frames)  # copies of the last frame

    def write(tmp: Path) -> None:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (width, height),
            fps=fps,
            codec="libx264",
            pix_fmt_out="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-f", "mp4", "-movflags", "+faststart"],
        )
        writer.send(None)  # start ffmpeg
        for frame in frames:
            writer.send(np.ascontiguousarray(_even(frame, height, width)))
        last = np.ascontiguousarray(_even(frames[-1], height, width))
        for _ in range(held):
            writer.send(last)
        writer.close()

    atomic.write_atomically(target, write)
    return target
