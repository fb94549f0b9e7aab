"""Matplotlib rendering of the swarm (imported lazily by the env, never by the simulation layers).

:class:`Renderer` keeps one figure for the whole episode and updates its artists
in place: one NaN-separated 3D line for all the links, one for all the paths,
one scatter per AR state (leader, moving, sensing, failed) and the shape, drawn
once (translucent) and rebuilt only when ``env.shape`` changes. The axes
decorations (panes, grid, tick labels, legend) are drawn once per set of axis
limits and kept as a picture; a frame restores it and draws the few dynamic
artists over it, instead of one ``Axes3D.plot`` call per link and per path.

:func:`draw_swarm` draws the same picture on any 3D axis once (the formation
figures of ``evaluate.py``).
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .engine.view import SwarmView

__all__ = ["Renderer", "render_modes", "draw_swarm", "SwarmArtists", "NoDisplayError", "TRAIL_STEPS",
           "MAX_LINKS"]

TRAIL_STEPS = 500  # the paths show this many most recent positions of each AR
# At most this many links are drawn (an even stride through the edge list): a
# rendezvoused swarm of 1,000 ARs has ~500,000, a solid grey ball either way.
MAX_LINKS = 20_000

# (label, colour, marker, size in pt^2) of each AR state, in drawing order.
_STATES = (
    ("moving", "0.4", "o", 6.0),
    ("sensing", "tab:blue", "D", 18.0),
    ("failed", "black", "x", 14.0),
    ("leader", "tab:red", "*", 40.0),
)
_LEGEND = {"moving": "sensor off", "sensing": "deployed", "failed": "failed", "leader": "leader"}


class NoDisplayError(RuntimeError):
    """``render_mode="human"`` was asked for where no window can be opened."""


def _state_masks(alive: np.ndarray, sensing: np.ndarray, destroyed: np.ndarray | None
                 ) -> dict[str, np.ndarray]:
    """Boolean masks (n,) of each AR state; the leader (slot 0) is only in ``leader``."""
    n = len(alive)
    leader = np.zeros(n, dtype=bool)
    leader[0] = alive[0] if n else False
    rest = alive & ~leader
    failed = np.zeros(n, dtype=bool) if destroyed is None else destroyed & ~alive
    return {"moving": rest & ~sensing, "sensing": rest & sensing, "failed": failed, "leader": leader}


def _cube_limits(bounds: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (3,) and half side of a cube holding ``bounds`` (2, 3) and ``pos`` (m, 3).

    Equal axis ranges keep a sphere round (Axes3D's box aspect is a cube).
    """
    lo, hi = np.array(bounds[0], dtype=float), np.array(bounds[1], dtype=float)
    if len(pos):
        lo = np.minimum(lo, pos.min(axis=0))
        hi = np.maximum(hi, pos.max(axis=0))
    return (lo + hi) / 2, float((hi - lo).max()) / 2 + 1e-9


def _set_polylines(line: Any, polylines: np.ndarray | None) -> None:
    """Show ``polylines`` (k, m, 3) -- k pieces of m vertices -- as one NaN-separated 3D line."""
    if polylines is None or polylines.size == 0:
        line.set_data_3d(np.zeros(0), np.zeros(0), np.zeros(0))
        return
    k, m, _ = polylines.shape
    xyz = np.full((k, m + 1, 3), np.nan)
    xyz[:, :m] = polylines
    xyz = xyz.reshape(-1, 3)
    line.set_data_3d(xyz[:, 0], xyz[:, 1], xyz[:, 2])


def _legend_entries() -> tuple[list, list[str]]:
    """Marker proxies and labels of the AR states (a 3D scatter's own legend handle is slower)."""
    from matplotlib.lines import Line2D

    order = ("moving", "sensing", "leader", "failed")
    style = {name: (color, marker, size) for name, color, marker, size in _STATES}
    handles = [Line2D([], [], linestyle="none", color=style[k][0], marker=style[k][1],
                      markersize=float(np.sqrt(style[k][2]))) for k in order]
    return handles, [_LEGEND[k] for k in order]


class SwarmArtists:
    """The artists of one 3D axis showing the swarm, updated in place.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.Axes3D
    legend : bool
        Add the legend of the AR states.
    title : matplotlib.text.Text, optional
        Where the title goes; default the axes title.
    """

    def __init__(self, ax: Any, legend: bool = True, title: Any = None):
        from matplotlib.ticker import MaxNLocator

        self.ax = ax
        self.title = ax.title if title is None else title
        self._shape: Any = None
        self._shape_art: Any = None
        # Links and paths are each ONE line whose pieces are separated by NaN
        # vertices: a Line3DCollection would build one Path object per segment
        # at every projection (~10 us each, 40 ms for the ~4,000 links of a
        # rendezvoused N = 100 swarm), one line projects and strokes in one go.
        (self.paths,) = ax.plot([], [], [], color="gold", linewidth=0.8, zorder=2)
        (self.links,) = ax.plot([], [], [], color="0.6", linewidth=0.3, zorder=3)
        empty = np.zeros(0)
        self.scatters = {
            # No depth shading: it re-derives every point's colour several times per draw
            # (~10 ms a frame); the links and the translucent shape give the depth cue.
            name: ax.scatter(empty, empty, empty, s=size, c=color, marker=marker, zorder=4 + k,
                             depthshade=False)
            for k, (name, color, marker, size) in enumerate(_STATES)
        }
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            # Tick labels are most of a frame's cost; five per axis still read well.
            axis.set_major_locator(MaxNLocator(5))
        if legend:
            ax.legend(*_legend_entries(), loc="upper left", fontsize=7)

    def dynamic(self) -> list:
        """The artists that change from frame to frame, back to front (shape first, title last)."""
        out = [] if self._shape_art is None else [self._shape_art]
        return [*out, self.paths, self.links, *self.scatters.values(), self.title]

    def set_shape(self, shape: Any) -> None:
        """Draw ``shape`` translucent; a no-op when it is the shape already drawn."""
        if shape is self._shape:
            return
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        if self._shape_art is not None:
            self._shape_art.remove()
        mesh = shape.to_trimesh()
        tris = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
        # Shaded once here (by face normal), as plot_trisurf shades; no edges (linewidth 0).
        self._shape_art = Poly3DCollection(tris, facecolors="tab:cyan", alpha=0.12, linewidths=0,
                                           shade=True, zorder=1)
        self.ax.add_collection3d(self._shape_art, autolim=False)
        self._shape = shape

    def update(self, shape: Any, pos: np.ndarray, alive: np.ndarray, sensing: np.ndarray,
               destroyed: np.ndarray | None = None, edges: np.ndarray | None = None,
               trails: np.ndarray | None = None, moved: np.ndarray | None = None,
               title: str = "") -> None:
        """Show one state of the swarm.

        Parameters
        ----------
        shape : Shape
        pos : (n, 3) float
            Positions of every AR slot.
        alive, sensing : (n,) bool
        destroyed : (n,) bool, optional
            Failed ARs, drawn where they were destroyed.
        edges : (e, 2) int, optional
            Neighbour links (at most :data:`MAX_LINKS` of them are drawn).
        trails : (t, n, 3) float, optional
            Position history, oldest first; drawn for the ARs in ``moved``.
        moved : (n,) bool, optional
        title : str
        """
        self.set_shape(shape)
        masks = _state_masks(alive, sensing, destroyed)
        for name, sc in self.scatters.items():
            p = pos[masks[name]]
            # set_offsets + set_3d_properties: the public way to move a 3D scatter's points.
            sc.set_offsets(p[:, :2])
            sc.set_3d_properties(p[:, 2], "z")
        if edges is not None and len(edges):
            edges = np.asarray(edges)
            if len(edges) > MAX_LINKS:
                edges = edges[:: -(-len(edges) // MAX_LINKS)]
            _set_polylines(self.links, pos[edges])
        else:
            _set_polylines(self.links, None)
        if trails is not None and moved is not None and len(trails) > 1 and moved.any():
            # (t, m, 3) -> (m, t, 3): one polyline per AR that moved.
            _set_polylines(self.paths, trails[:, moved].transpose(1, 0, 2))
        else:
            _set_polylines(self.paths, None)
        c, half = _cube_limits(shape.bounds, pos[alive])
        self.ax.set_xlim(c[0] - half, c[0] + half)
        self.ax.set_ylim(c[1] - half, c[1] + half)
        self.ax.set_zlim(c[2] - half, c[2] + half)
        if self.title is self.ax.title:
            self.ax.set_title(title, fontsize=9)
        else:
            self.title.set_text(title)


def draw_swarm(ax: Any, shape: Any, pos: np.ndarray, alive: np.ndarray, sensing: np.ndarray,
               edges: np.ndarray | None = None, trails: np.ndarray | None = None,
               moved: np.ndarray | None = None, title: str = "",
               destroyed: np.ndarray | None = None) -> SwarmArtists:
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
    title : str
    destroyed : (n,) bool, optional
        Failed ARs.

    Returns
    -------
    SwarmArtists
        The artists, for further updates.
    """
    art = SwarmArtists(ax)
    art.update(shape, pos, alive, sensing, destroyed, edges, trails, moved, title)
    return art


def render_modes() -> list[str]:
    """The render modes that work here: ``"rgb_array"`` always (offscreen), ``"human"`` where a
    window can be opened. The envs' ``metadata["render_modes"]``, so that checkers that try
    every listed mode (PettingZoo's ``render_test``, Gymnasium's ``check_env``) pass headless."""
    return ["human", "rgb_array"] if _has_display() else ["rgb_array"]


def _has_display() -> bool:
    """Whether a GUI window can be opened (X11 or Wayland on Linux; always on macOS/Windows)."""
    if sys.platform.startswith("linux") or "bsd" in sys.platform:
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _interactive_pyplot() -> Any:
    """pyplot on an interactive backend, or :class:`NoDisplayError` saying why there is none."""
    if not _has_display():
        raise NoDisplayError(
            "render_mode='human' needs a display, but none exists (DISPLAY and WAYLAND_DISPLAY "
            "are unset): use render_mode='rgb_array' for frames, or run under a desktop or xvfb-run")
    import matplotlib
    import matplotlib.pyplot as plt
    from matplotlib.backends import BackendFilter, backend_registry

    interactive = {b.lower() for b in backend_registry.list_builtin(BackendFilter.INTERACTIVE)}
    if matplotlib.get_backend().lower() not in interactive:
        # Agg was chosen (by a plotting script, or by matplotlib for want of a usable display):
        # try the usual GUI toolkits.
        errors = []
        for name in ("QtAgg", "TkAgg", "GTK4Agg", "GTK3Agg", "WXAgg", "macosx"):
            try:
                plt.switch_backend(name)
                break
            except (ImportError, RuntimeError) as exc:
                errors.append(f"{name}: {exc}")
        else:
            where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or "the desktop"
            raise NoDisplayError(
                f"render_mode='human' could not open a window on {where!r}: no interactive matplotlib "
                "backend starts (is the display server running? is tkinter or PyQt installed?); use "
                "render_mode='rgb_array' for frames. Tried " + "; ".join(errors))
    plt.ion()
    return plt


class Renderer:
    """One figure per env; :meth:`draw` updates it and returns an (H, W, 3) uint8 frame.

    Parameters
    ----------
    size : (width, height) int
        Frame size in pixels.
    human : bool
        Show the figure in an interactive window (raises :class:`NoDisplayError`
        if there is no display); otherwise draw offscreen with Agg.
    """

    def __init__(self, size: tuple[int, int], human: bool = False):
        dpi = 100
        figsize = (size[0] / dpi, size[1] / dpi)
        self.human = human
        self.size = tuple(size)
        if human:
            self._plt = _interactive_pyplot()
            self.fig = self._plt.figure(figsize=figsize, dpi=dpi)
        else:
            # A bare Agg figure: no pyplot, so no global backend switch and no figure registry.
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._plt = None
            self.fig = Figure(figsize=figsize, dpi=dpi)
            FigureCanvasAgg(self.fig)
        ax = self.fig.add_subplot(projection="3d")
        # A figure text where the axes title would be: the axes reposition their title on every
        # full draw, which the frames (drawn over a kept background) skip.
        title = self.fig.text(0.5, 1.0 - 45.0 / 480.0, "", ha="center", va="center", fontsize=9)
        self.artists = SwarmArtists(ax, title=title)
        self._background: Any = None
        self._background_key: tuple | None = None

    def draw(self, view: SwarmView) -> np.ndarray:
        """Draw a swarm's current state.

        Parameters
        ----------
        view : SwarmView
            The swarm (``env.view``, or ``venv.view(k)``).

        Returns
        -------
        (H, W, 3) uint8
        """
        w = view
        trails = np.asarray(w.trails[-TRAIL_STEPS:]) if len(w.trails) > 1 else None
        self.artists.update(w.shape, w.pos, w.alive, w.sensing, w.destroyed, w.network.edges,
                            trails, w.moved & w.alive,
                            title=f"t = {w.t:.0f} s   coverage {w.coverage:.3f}")
        canvas = self.fig.canvas
        if self.human:
            # The user may orbit the window's view at any time: a full draw each frame.
            canvas.draw()
            frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
            canvas.flush_events()
            self._plt.pause(0.001)
            return frame
        ax = self.artists.ax
        key = (ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d(), ax.elev, ax.azim, ax.roll)
        if key != self._background_key:
            self._draw_background()
            self._background_key = key
        canvas.restore_region(self._background)
        for art in self.artists.dynamic():
            if hasattr(art, "do_3d_projection"):
                art.do_3d_projection()
            ax.draw_artist(art)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def _draw_background(self) -> None:
        """Draw and keep everything but the swarm and the title: panes, grid, ticks, labels, legend.

        Tick labels are a third of a frame's cost and change only with the axis
        limits (which follow the shape, and the swarm only where it leaves the
        shape's box): a frame restores this picture and draws the dynamic artists
        over it, in the order shape, paths, links, ARs, title.
        """
        dynamic = self.artists.dynamic()
        for art in dynamic:
            art.set_visible(False)
        canvas = self.fig.canvas
        canvas.draw()
        self._background = canvas.copy_from_bbox(self.fig.bbox)
        for art in dynamic:
            art.set_visible(True)

    def close(self) -> None:
        """Close the window (human mode) and drop the figure."""
        if self._plt is not None:
            self._plt.close(self.fig)
        self.fig = None
