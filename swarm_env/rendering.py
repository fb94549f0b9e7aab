"""Offscreen matplotlib rendering of the swarm (imported lazily by the env)."""

from __future__ import annotations

import numpy as np

__all__ = ["Renderer", "draw_swarm"]


def draw_swarm(ax, shape, pos: np.ndarray, alive: np.ndarray, sensing: np.ndarray,
               edges: np.ndarray | None = None, trails: np.ndarray | None = None,
               moved: np.ndarray | None = None, title: str = "") -> None:
    """Draw shape, ARs, links and paths on a 3D matplotlib axis.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.Axes3D
    shape : Shape
    pos : (n, 3) float
    alive, sensing : (n,) bool
    edges : (e, 2) int, optional
        Neighbour links to draw.
    trails : (t, n, 3) float, optional
        Position history; drawn for ARs in ``moved``.
    moved : (n,) bool, optional
    """
    mesh = shape.to_trimesh()
    v, f = mesh.vertices, mesh.faces
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=f, color="tab:cyan", alpha=0.12,
                    linewidth=0)
    if trails is not None and moved is not None and len(trails) > 1:
        for i in np.flatnonzero(moved):
            tr = trails[:, i]
            ax.plot(tr[:, 0], tr[:, 1], tr[:, 2], color="gold", linewidth=0.8)
    if edges is not None and len(edges):
        segs = pos[edges]
        for s in segs[:2000]:
            ax.plot(s[:, 0], s[:, 1], s[:, 2], color="0.6", linewidth=0.3)
    idle = alive & ~sensing
    ax.scatter(*pos[idle].T, s=6, c="0.4", label="sensor off")
    ax.scatter(*pos[alive & sensing].T, s=18, c="tab:blue", marker="D", label="deployed")
    ax.scatter(*pos[:1].T, s=40, c="tab:red", marker="*", label="leader")
    lo, hi = shape.bounds
    lo = np.minimum(lo, pos[alive].min(axis=0) if alive.any() else lo)
    hi = np.maximum(hi, pos[alive].max(axis=0) if alive.any() else hi)
    c, half = (lo + hi) / 2, (hi - lo).max() / 2 + 1e-9
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] - half, c[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(loc="upper left", fontsize=7)


class Renderer:
    """Keeps one matplotlib figure; ``draw(env)`` returns an (H, W, 3) uint8 frame."""

    def __init__(self, size: tuple[int, int], human: bool = False):
        import matplotlib

        if not human:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        self.plt = plt
        self.human = human
        dpi = 100
        self.fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
        self.size = size

    def draw(self, env) -> np.ndarray:
        w = env.world
        self.fig.clf()
        ax = self.fig.add_subplot(projection="3d")
        trails = np.asarray(env.trails[-500:]) if env.trails else None
        draw_swarm(ax, env.shape, w.pos, w.alive, w.sensing, env.network.edges, trails,
                   w.moved & w.alive,
                   title=f"t = {env.t:.0f} s   coverage {env.coverage.fraction:.3f}")
        self.fig.canvas.draw()
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            self.plt.pause(0.001)
        return frame

    def close(self) -> None:
        self.plt.close(self.fig)
