"""The documentation's pictures, rendered by the package itself (``render_mode="rgb_array"``).

    python scripts/render_docs_images.py        # writes docs/assets/*.png

Each picture is a frame of an environment's own ``render()`` partway through an episode with
action 0 (the problem's controller drives); the README shows the first one.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import matplotlib.image
import numpy as np

ASSETS = Path(__file__).resolve().parent.parent / "docs" / "assets"

#: (file, environment id, its arguments, seed, steps to render after)
PICTURES = [
    (
        "random_tracks.png",
        "DiffDriveWheels-v0",
        {"problem": "random_tracks", "residual": True},
        3,
        1000,
    ),
    ("wheels.png", "DiffDriveWheels-v0", {"problem": "empty"}, 0, 450),
    ("gains.png", "DiffDriveGains-v0", {"problem": "figure_eight"}, 0, 104),
    ("obstacles.png", "DiffDriveGains-v0", {"problem": "obstacles"}, 0, 63),
]


def render(env_id: str, kwargs: dict, seed: int, steps: int) -> np.ndarray:
    """The frame of ``env_id`` after ``steps`` steps of the episode of ``seed``, driven by the
    problem's controller (action 0 of a residual or gain env; the plain wheel env is given
    the controller's own commands)."""
    env = gym.make(f"diffsim_env:{env_id}", render_mode="rgb_array", **kwargs)
    env.reset(seed=seed)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    if env_id == "DiffDriveWheels-v0" and not kwargs.get("residual"):
        # Plain wheel commands: replay the controller's own commands from a simulator.
        import diffsim_env

        sim = diffsim_env.Simulator(env.unwrapped.problem, seed=seed)
        u = env.unwrapped.problem.max_wheel_speed
        for _ in range(steps):
            rec = sim.tick()
            env.step(np.array([rec["ur_cmd"], rec["ul_cmd"]], dtype=np.float32) / u)
    else:
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    frame = env.render()
    env.close()
    return frame


def main() -> None:
    ASSETS.mkdir(parents=True, exist_ok=True)
    for name, env_id, kwargs, seed, steps in PICTURES:
        matplotlib.image.imsave(ASSETS / name, render(env_id, kwargs, seed, steps))
        print(ASSETS / name)


if __name__ == "__main__":
    main()
