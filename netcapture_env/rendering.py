"""Rendering of a capture with matplotlib (3-D) and recording of episodes with imageio.

matplotlib is a core dependency (both render modes draw with it, and Gymnasium's env checker
makes the env in each); imageio, for recording, is the ``render`` extra. Both are imported only
here, when first used.
``rgb_array`` frames are drawn on a matplotlib ``Figure`` with the Agg canvas (headless, no pyplot
global state); ``human`` opens a pyplot window.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

from physics import Model
from physics.params import check_int, check_positive
from physics.rigid import quat_to_matrix

__all__ = ["Renderer", "record_episode"]

_VIDEO = (".mp4", ".mov", ".avi", ".mkv")  # written through imageio's ffmpeg backend
_EXTRA = 'install the render extra: pip install "netcapture[render]"'


def _require_matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the install
        raise DependencyNotInstalled(
            "matplotlib is not installed (a dependency of netcapture): "
            'pip install "matplotlib>=3.7"'
        ) from e
    return matplotlib


class Renderer:
    """Draws the net (threads as lines), the actuators (big markers), their targets and the
    debris mesh at its pose. ``mode``: ``"rgb_array"`` or ``"human"``."""

    def __init__(self, mode: str, width: int, height: int, *, fps: float = 20.0):
        _require_matplotlib()
        self.mode = mode
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        dpi = 100
        self.canvas: Any
        if mode == "human":
            import matplotlib.pyplot as plt

            self._plt = plt
            plt.ion()
            self.fig: Any = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
            self.canvas = self.fig.canvas
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
            self.canvas = FigureCanvasAgg(self.fig)
        self.ax: Any = self.fig.add_subplot(projection="3d")

    def draw(
        self,
        model: Model,
        x: np.ndarray,
        debris_pos: np.ndarray,
        debris_quat: np.ndarray,
        shape_id: int,
        targets: np.ndarray,
        *,
        title: str = "",
    ) -> np.ndarray | None:
        """One frame of one env: node positions x [m] (N, 3), debris pose, targets (4, 3) [m].

        Returns an (H, W, 3) uint8 frame in ``rgb_array`` mode, None in ``human`` mode.
        """
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        ax = self.ax
        ax.cla()
        x = np.where(np.isfinite(x), x, 0.0)
        segs = x[model.edges]  # (T, 2, 3)
        ax.add_collection3d(Line3DCollection(segs, colors="tab:blue", linewidths=0.6))
        act = x[model.actuators]
        ax.scatter(act[:, 0], act[:, 1], act[:, 2], s=90, c="tab:red", depthshade=False)
        ax.scatter(targets[:, 0], targets[:, 1], targets[:, 2], s=40, c="tab:green", marker="x")
        shape = model.debris.shapes[int(shape_id)]
        rot = quat_to_matrix(np.asarray(debris_quat, float)[None])[0]
        if np.isfinite(rot).all() and np.isfinite(debris_pos).all():
            verts = np.asarray(shape.mesh.vertices) @ rot.T + debris_pos
            faces = np.asarray(shape.mesh.faces)
            ax.plot_trisurf(
                verts[:, 0],
                verts[:, 1],
                verts[:, 2],
                triangles=faces,
                color="0.55",
                alpha=0.9,
                linewidth=0.2,
                edgecolor="0.3",
            )
        c = x.mean(axis=0)
        h = 0.4
        ax.set_xlim(c[0] - h, c[0] + h)
        ax.set_ylim(c[1] - h, c[1] + h)
        ax.set_zlim(c[2] - h, c[2] + h)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(title, fontsize=9)
        if self.mode == "human":
            self.canvas.draw_idle()
            self._plt.pause(1.0 / self.fps)
            return None
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3]
        return np.ascontiguousarray(frame, dtype=np.uint8)

    def close(self) -> None:
        if self.mode == "human":
            self._plt.close(self.fig)
        self.fig.clear()


def record_episode(
    env: Any,
    policy_fn: Callable[[Any], Any],
    path: str | Path,
    *,
    seed: int | None = None,
    max_steps: int | None = None,
    fps: float | None = None,
) -> dict[str, Any]:
    """Run one episode of ``env`` (made with ``render_mode="rgb_array"``) with
    ``action = policy_fn(obs)`` and write its frames to ``path`` (``.gif``, or ``.mp4`` with
    ``imageio[ffmpeg]``).

    Returns ``{"steps", "return", "frames", "info"}`` (info of the last step).
    """
    try:
        import imageio.v3 as iio
    except ImportError as e:  # pragma: no cover - depends on the install
        raise DependencyNotInstalled(f"imageio is not installed; {_EXTRA}") from e
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"env.render_mode: must be 'rgb_array', got {env.render_mode!r}")
    # Checked before the episode runs: each of these used to fail only when the frames were
    # written (fps=0 was taken as the default in silence), or deep in pathlib where the policy
    # and the path were given the wrong way round.
    if not callable(policy_fn):
        raise ValueError(f"policy_fn: must be a callable obs -> action, got {policy_fn!r}")
    if not isinstance(path, str | os.PathLike):
        raise ValueError(f"path: must be a str or a path (.gif, .mp4, ...), got {path!r}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", *_VIDEO):
        raise ValueError(f"path: must end in .gif or one of {', '.join(_VIDEO)}, got {path.name!r}")
    if not path.parent.is_dir():
        raise ValueError(f"path: the folder {path.parent} does not exist")
    if fps is not None:
        check_positive("fps", fps)
    if max_steps is not None:
        check_int("max_steps", max_steps, 1)
    obs, info = env.reset(seed=seed)
    frames = [env.render()]
    total, steps = 0.0, 0
    while max_steps is None or steps < max_steps:
        obs, reward, terminated, truncated, info = env.step(policy_fn(obs))
        total += float(reward)
        steps += 1
        frames.append(env.render())
        if terminated or truncated:
            break
    rate = env.metadata.get("render_fps", 20) if fps is None else fps
    if suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 / rate, loop=0)
    else:
        try:
            iio.imwrite(path, np.stack(frames), fps=rate)
        except Exception as e:
            raise DependencyNotInstalled(
                f"writing {suffix} needs an ffmpeg backend: pip install imageio[ffmpeg] ({e})"
            ) from e
    return {"steps": steps, "return": total, "frames": len(frames), "info": info}
