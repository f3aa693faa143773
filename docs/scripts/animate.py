"""Animations of the documentation: one episode of each environment, as a GIF.

Usage::

    python docs/scripts/animate.py OUT_DIR

writes ``OUT_DIR/travnav.gif`` (the SCvx expert on episode 0 of the ``test`` suite of
``TravNav-v1``) and ``OUT_DIR/travtrack.gif`` (the same expert tracking the episode's
SCvx reference on ``TravTrack-v1`` under a steering bias of 0.2 rad/s). Frames are the
environments' own ``render_mode="rgb_array"`` render; ``make docs`` runs this script.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image

import trav_env  # registers TravNav-v1
import trav_env.baselines  # noqa: F401  (registers TravTrack-v1)
from trav_env.baselines.registry import make_agent
from trav_env.fileio import atomic_write

#: Frame side, pixels, and frames per second of the GIF (one frame per control period).
SIZE = 420
FPS = 5
EPISODES = {
    "travnav.gif": ("trav_env:TravNav-v1", {}),
    "travtrack.gif": (
        "trav_env.baselines:TravTrack-v1",
        {"steering_bias": 0.2, "plan_cache_disk": False},
    ),
}


def episode_frames(env_id: str, config: dict, seed: int = 0) -> list[np.ndarray]:
    """The rendered frames of one episode of the SCvx expert (episode ``seed`` of ``test``)."""
    env = gym.make(
        env_id, render_mode="rgb_array", render_size=SIZE, terrain_seeds="test", **config
    )
    agent = make_agent("scvx")
    obs, info = env.reset(seed=seed)
    agent.reset(env, info)
    frames = [env.render()]
    done = False
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        frames.append(env.render())
        done = terminated or truncated
    env.close()
    return frames


def write_gif(frames: list[np.ndarray], path: Path) -> None:
    """One GIF of ``frames`` at :data:`FPS`, the last frame held for a second, atomically."""
    images = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE) for f in frames]
    durations = [1000 // FPS] * (len(images) - 1) + [1000]
    atomic_write(
        path,
        lambda handle: images[0].save(
            handle,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=durations,
            loop=0,
            optimize=True,
        ),
    )


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python docs/scripts/animate.py OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name, (env_id, config) in EPISODES.items():
        frames = episode_frames(env_id, config)
        write_gif(frames, out / name)
        print(f"{out / name}: {len(frames)} frames, {(out / name).stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
