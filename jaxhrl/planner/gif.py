"""Animated GIF of one planner episode, the current (skill, goal) written on every frame."""

from __future__ import annotations

import pathlib

import numpy as np
from PIL import Image, ImageDraw

from jaxhrl.env import grammar

TILE = 16  # pixels per cell


class EpisodeRecorder:
    """``on_step`` hook for `planner_eval.evaluate_planner` with one env: keeps captioned frames."""

    def __init__(self):
        self.frames: list[Image.Image] = []

    def _capture(self, env, caption: str) -> None:
        image = Image.fromarray(np.asarray(env.unwrapped.get_frame(highlight=True, tile_size=TILE)))
        canvas = Image.new("RGB", (image.width, image.height + 18), "black")
        canvas.paste(image, (0, 18))
        ImageDraw.Draw(canvas).text((4, 3), caption, fill="white")
        self.frames.append(canvas)

    def __call__(self, runner) -> None:
        choice = int(runner.last_choice[0])
        self._capture(runner.vec.envs[0], f"{grammar.CHOICES[choice].skill}: {grammar.CHOICES[choice].text}")

    def save(self, path, ms_per_frame: int = 80) -> None:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.frames[0].save(path, save_all=True, append_images=self.frames[1:], duration=ms_per_frame, loop=0)
