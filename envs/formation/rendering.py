"""Frames of the formation task (Pillow) and an episode-to-GIF helper."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw

from envs.formation.geometry import knn_adjacency

if TYPE_CHECKING:
    from envs.formation.formation import FormationEnv

BACKGROUND = (255, 255, 255)
AGENT = (52, 101, 164)
OBSTACLE = (60, 60, 60)
CENTRE = (204, 0, 0)
VERTEX = (230, 150, 150)
EDGE = (120, 180, 120)
PATH = (240, 200, 200)


def draw_frame(env: FormationEnv) -> np.ndarray:
    """An RGB frame ``(size, size, 3)`` uint8: edges, centre path, target, vertices, obstacles, agents."""
    cfg = env.config
    size = cfg.render_size
    img = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(img)

    def px(p: np.ndarray) -> tuple[float, float]:
        return ((p[0] + 1) / 2 * (size - 1), (1 - (p[1] + 1) / 2) * (size - 1))

    def circle(
        p: np.ndarray, r: float, fill: Any = None, outline: Any = None, width: int = 1
    ) -> None:
        x, y = px(p)
        rp = r / 2 * size
        draw.ellipse([x - rp, y - rp, x + rp, y + rp], fill=fill, outline=outline, width=width)

    draw.line([px(q) for q in env.path.points[::8]] + [px(env.path.target)], fill=PATH, width=2)
    adjacency = np.triu(knn_adjacency(env.pos, cfg.k_neighbors, cfg.comm_range), 1)
    for i, j in zip(*np.nonzero(adjacency)):
        draw.line([px(env.pos[i]), px(env.pos[j])], fill=EDGE, width=2)
    for v in env.vertices:
        circle(v, cfg.agent_radius * 0.6, outline=VERTEX, width=2)
    t = px(env.path.target)
    s = size * 0.02
    draw.polygon(
        [(t[0], t[1] - s), (t[0] - s, t[1] + s), (t[0] + s, t[1] + s)], outline=CENTRE, width=2
    )
    c = px(env.centre)
    star = [
        (
            c[0] + (s if k % 2 == 0 else s / 2.5) * np.cos(np.pi / 2 + k * np.pi / 5),
            c[1] - (s if k % 2 == 0 else s / 2.5) * np.sin(np.pi / 2 + k * np.pi / 5),
        )
        for k in range(10)
    ]
    draw.polygon(star, fill=CENTRE)
    for p, r in zip(env.obstacle_pos, env.obstacle_radius):
        circle(p, r, fill=OBSTACLE)
    for p in env.pos:
        circle(p, cfg.agent_radius, fill=AGENT)
    draw.text((4, 4), f"t={env.steps}", fill=(0, 0, 0))
    return np.asarray(img)


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: int = 10) -> Path:
    """Write RGB frames as an animated GIF; returns the path."""
    if not frames:
        raise ValueError("write_gif: no frames to write")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


def record_episode(
    env: FormationEnv, act: Callable[[dict], dict], path: str | Path, seed: int | None = None
) -> tuple[Path, dict[str, Any]]:
    """Play one episode of ``env`` (render_mode ``"rgb_array"``) with ``act(observations) ->
    actions`` and write it as a GIF. Returns the path and the first agent's episode-end info."""
    if env.render_mode != "rgb_array":
        raise ValueError("record_episode needs an env built with render_mode='rgb_array'")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    info: dict[str, Any] = {}
    while env.agents:
        first = env.agents[0]
        obs, _, _, _, infos = env.step(act(obs))
        frames.append(env.render())
        info = infos.get(first, info)
    return write_gif(frames, path, fps=env.metadata["render_fps"]), info
