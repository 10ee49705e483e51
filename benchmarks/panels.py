"""Explanation-panel rendering for the trust-study stimuli: the two costs that dominate a video.

1. The haptic panel per video frame: the cached gripper drawing recoloured in numpy (what
   ``howwhy.studies.bottle.panels.haptic_panel`` does) against drawing the whole panel with
   matplotlib every frame.
2. GIF encoding of a 60-frame familiarisation video: fast-octree quantisation (what
   ``howwhy.studies.bottle.video_encoding.write_video`` does) against Pillow's default median cut.
"""

from __future__ import annotations

import io

import numpy as np
from harness import best_time, report
from PIL import Image

from howwhy.studies.bottle import panels as ep

MAX_FORCE, MAX_OPENING = 85.0, 0.11


def frames(count: int) -> list[tuple[np.ndarray, float]]:
    """Forces and openings that sweep the range, as during a push-twist action."""
    t = np.linspace(0, 1, count)
    forces = np.stack([15 * np.ones(count), np.sin(6 * t), -60 * t], axis=1)
    return list(zip(forces, MAX_OPENING * (1 - 0.4 * t), strict=True))


def cached(sweep):
    for force, opening in sweep:
        ep.haptic_panel(force, opening, MAX_FORCE, MAX_OPENING)


def redrawn(sweep):
    draw = ep._haptic_drawing.__wrapped__  # the same drawing without the cache
    for force, opening in sweep:
        level = round(opening / MAX_OPENING * (ep.OPENING_LEVELS - 1))
        image, palm = draw(level, MAX_FORCE, 320, 240)
        image = image.copy()
        image[palm] = np.round(np.asarray(ep.palm_colour(np.linalg.norm(force), MAX_FORCE)) * 255)


def gif(images, fast: bool) -> None:
    if fast:
        images = [
            i.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
            for i in images
        ]
    buffer = io.BytesIO()
    images[0].save(buffer, "GIF", save_all=True, append_images=images[1:], duration=33, loop=0)


def main():
    sweep = frames(60)
    cached(sweep)  # warm the cache: a video's frames reuse at most 32 drawings
    report(
        "haptic panel",
        best_time(lambda: cached(sweep), 3),
        best_time(lambda: redrawn(sweep), 1),
        "full matplotlib redraw per frame",
        "60 frames, 320x240",
    )
    steps = [{"approach": 1}, {"grasp": 1}, {"push": 0.6, "pinch": 0.2, "twist": 0.2}]
    view = ep.prefix_tree_view(["approach", "grasp"], steps, chosen="push")
    video = [
        Image.fromarray(
            np.concatenate(
                [
                    np.full((300, 400, 3), 200, np.uint8),
                    ep.gep_panel(view, f, o, MAX_FORCE, MAX_OPENING, height=300),
                ],
                axis=1,
            )
        )
        for f, o in sweep
    ]
    report(
        "GIF encoding",
        best_time(lambda: gif(video, True), 3),
        best_time(lambda: gif(video, False), 3),
        "Pillow's default median cut",
        "60 frames, 720x300",
    )


if __name__ == "__main__":
    main()
