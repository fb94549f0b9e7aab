"""Record an episode and write it as one self-contained interactive HTML replay (issue 14).

:class:`RecordReplay` wraps the ParallelEnv and, after reset and every step,
records what an experimenter watches (no AR observes these): the positions and
states of every AR slot, the network's links, the shape, coverage and the
connected fraction. Positions, states and links are stored as *changes* only
(the ARs of the paper's Algorithm 1 move one at a time, links rarely change),
so memory grows with the motion, not with N x steps.

:meth:`RecordReplay.write_html` writes one HTML file with the data and a small
dependency-free viewer (plain JavaScript on a 2D canvas: nothing is fetched,
no WebGL needed): the shape translucent, ARs coloured by state, links, paths so
far, a timeline (play/pause, speed, slider), a coverage / connected-fraction
chart linked to the slider, and orbit / zoom / pan with the mouse. Long episodes
stay small: at most ``max_frames`` frames (evenly subsampled, the last and
every shape change kept), positions quantised to 1/20,000 of the scene and
delta-encoded frame to frame, links as added/removed edge lists.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

import numpy as np
from pettingzoo.utils import BaseParallelWrapper

from ._view import view_of

__all__ = ["RecordReplay", "STATE_CODES"]

# AR state codes of the replay (0: slot never used).
STATE_CODES = {"unused": 0, "moving": 1, "sensing": 2, "failed": 3, "leader": 4}
_QUANTA = 20_000  # positions are stored on a grid of (scene size) / _QUANTA
_MAX_CHART_POINTS = 2_000
_FEATURE_ANGLE = 0.35  # rad: mesh edges this sharp are outlined (a box's edges, not a sphere's facets)


def state_codes(alive: np.ndarray, sensing: np.ndarray, destroyed: np.ndarray) -> np.ndarray:
    """The replay state of every AR slot.

    Parameters
    ----------
    alive, sensing, destroyed : (n,) bool

    Returns
    -------
    (n,) uint8
        :data:`STATE_CODES`: the leader (slot 0) is ``leader``; other alive ARs
        ``sensing`` or ``moving`` (sensor off); destroyed ones ``failed``.
    """
    codes = np.zeros(len(alive), dtype=np.uint8)
    codes[alive] = STATE_CODES["moving"]
    codes[alive & sensing] = STATE_CODES["sensing"]
    codes[destroyed & ~alive] = STATE_CODES["failed"]
    if len(codes) and alive[0]:
        codes[0] = STATE_CODES["leader"]
    return codes


def _edge_keys(edges: np.ndarray, n: int) -> np.ndarray:
    """Sorted int64 keys ``i * n + j`` (i < j) of (e, 2) undirected edges."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    key = e[:, 0] * n + e[:, 1]
    # The env's edges are CSR upper pairs, already sorted: then the sort is skipped.
    if len(key) and (np.any(e[:, 0] >= e[:, 1]) or np.any(key[1:] <= key[:-1])):
        key = np.unique(np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1]))
    return key


def _mesh_record(shape: Any) -> dict[str, np.ndarray]:
    """Vertices (v, 3) float, faces (f, 3) int and feature edges (k, 2) int of ``shape``'s mesh."""
    mesh = shape.to_trimesh()
    sharp = mesh.face_adjacency_angles > _FEATURE_ANGLE
    return {"vertices": np.asarray(mesh.vertices, dtype=np.float64),
            "faces": np.asarray(mesh.faces, dtype=np.int64),
            "edges": np.asarray(mesh.face_adjacency_edges[sharp], dtype=np.int64).reshape(-1, 2)}


class RecordReplay(BaseParallelWrapper):
    """Record any policy's episode for :meth:`write_html`.

    Works with any wrapper order: world events (``set_shape``, ``destroy``,
    ``add_agents``) need not go through this wrapper, their effects are seen at
    the next step (and in :meth:`snapshot`).

    Parameters
    ----------
    env : SwarmEnv (or a wrapper of one)
    max_frames : int
        Default frame budget of :meth:`write_html` (>= 2).

    Attributes
    ----------
    n_records : int
        States recorded since reset (reset and every step).
    """

    def __init__(self, env: Any, max_frames: int = 1500):
        super().__init__(env)
        self.view = view_of(env, "RecordReplay")
        if int(max_frames) != max_frames or max_frames < 2:
            raise ValueError(f"max_frames={max_frames!r} is invalid: allowed an integer >= 2")
        self.max_frames = int(max_frames)
        self._clear()

    # ------------------------------------------------------------- the API
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._clear()
        self._seed = seed
        self.snapshot(infos)
        return obs, infos

    def step(self, actions: dict):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        self.snapshot(infos)
        return obs, rewards, terminations, truncations, infos

    @property
    def n_records(self) -> int:
        return len(self._t)

    def snapshot(self, infos: dict | None = None) -> None:
        """Record the env's current state (called by reset and step; call it after an event to
        show the state between two steps).

        Parameters
        ----------
        infos : dict, optional
            The env's infos (any agent's team info is read); by default the
            values are read from the env itself.
        """
        base = w = self.view
        n = w.n_slots
        if self._pos is None:
            self._pos = np.full((n, 3), np.nan)
            self._codes = np.zeros(n, dtype=np.uint8)
            self._keys = np.zeros(0, dtype=np.int64)
        info = next(iter(infos.values())) if infos else None
        cov = info["coverage"] if info is not None else base.coverage
        conn = info["connected_fraction"] if info is not None else base.connected_fraction
        self._step.append(int(base.step_count))
        self._t.append(float(base.t))
        self._cov.append(float(cov))
        self._conn.append(float(conn))
        # Only slots ever used carry a position (free reserve slots sit at the origin).
        used = w.alive | w.destroyed
        pos = np.where(used[:, None], w.pos, np.nan)
        changed = np.flatnonzero(np.any(pos != self._pos, axis=1) & used)
        self._dpos.append((changed.astype(np.int32), pos[changed].astype(np.float64)))
        self._pos = pos
        if len(changed):
            p = pos[changed]
            self._lo = np.minimum(self._lo, p.min(axis=0))
            self._hi = np.maximum(self._hi, p.max(axis=0))
        codes = state_codes(w.alive, w.sensing, w.destroyed)
        ch = np.flatnonzero(codes != self._codes)
        self._dstate.append((ch.astype(np.int32), codes[ch]))
        self._codes = codes
        net = base.network
        if net is not self._net:  # the env makes a new Network object only when links may change
            self._net = net
            keys = _edge_keys(net.edges, n)
            self._dedges.append((np.setdiff1d(keys, self._keys, assume_unique=True),
                                 np.setdiff1d(self._keys, keys, assume_unique=True)))
            self._keys = keys
        else:
            self._dedges.append(None)
        if base.shape is not self._shape:
            self._shape = base.shape
            self._shapes.append((len(self._t) - 1, _mesh_record(base.shape), base.shape))

    # ------------------------------------------------------------- writing
    def replay_data(self, max_frames: int | None = None, title: str = "",
                    series: Mapping[str, Sequence[float]] | None = None) -> dict:
        """The JSON-ready data of :meth:`write_html`.

        Parameters
        ----------
        max_frames : int, optional
            Frame budget (default ``self.max_frames``): every k-th recorded state
            with k = ceil(records / max_frames), plus the last one and each shape
            change (so a few more frames than the budget are possible).
        title : str
        series : mapping, optional
            ``coverage`` and/or ``connected_fraction``, (n_records,) each, to
            show instead of the env's infos: e.g. ``MetricsRecorder.series()``,
            whose coverage estimate may use more sample points.

        Returns
        -------
        dict
            ``frames``: per frame ``step``, ``t``, ``coverage``, ``connected``
            (lists) and ``pos`` (per frame the flat list ``[slot, dx, dy, dz,
            ...]`` of quantised position changes), ``state`` (``[slot, code,
            ...]``), ``edges_add`` / ``edges_del`` (edge keys ``i * n_slots +
            j``), ``shape`` (index into ``shapes``); ``chart``: ``t``,
            ``coverage``, ``connected`` of up to 2,000 recorded states;
            ``shapes``: quantised mesh ``vertices`` (flat), ``faces`` (flat),
            feature ``edges`` (flat); ``origin`` (3,), ``q`` (grid step, m),
            ``n_slots``, ``r_sc``, ``title``, and a summary.
        """
        if not self._t:
            raise RuntimeError("nothing recorded: call reset() first")
        budget = self.max_frames if max_frames is None else int(max_frames)
        if budget < 2:
            raise ValueError(f"max_frames={max_frames!r} is invalid: allowed an integer >= 2")
        base = self.view
        n = base.n_slots
        r = len(self._t)
        cov_all, conn_all = list(self._cov), list(self._conn)
        for key, target in (("coverage", cov_all), ("connected_fraction", conn_all)):
            if series is not None and key in series:
                values = np.asarray(series[key], dtype=np.float64)
                if values.shape != (r,):
                    raise ValueError(f"series[{key!r}] has shape {values.shape}: allowed ({r},), one "
                                     "value per recorded state")
                target[:] = values.tolist()
        stride = max(1, math.ceil(r / budget))
        pick = np.zeros(r, dtype=bool)
        pick[::stride] = True
        pick[-1] = True
        for rec, *_ in self._shapes:
            pick[rec] = True
        # Scene box: every position and every shape; the grid origin is its corner.
        lo, hi = self._lo.copy(), self._hi.copy()
        for _, mesh, _ in self._shapes:
            lo = np.minimum(lo, mesh["vertices"].min(axis=0))
            hi = np.maximum(hi, mesh["vertices"].max(axis=0))
        if not np.all(np.isfinite(lo)):
            lo, hi = np.full(3, -1.0), np.full(3, 1.0)
        q = float(max((hi - lo).max(), 1e-6)) / _QUANTA
        origin = lo

        frames: dict[str, list] = {k: [] for k in ("step", "t", "coverage", "connected", "pos", "state",
                                                   "edges_add", "edges_del", "shape")}
        shown_q = np.zeros((n, 3), dtype=np.int64)
        shown_codes = np.zeros(n, dtype=np.uint8)
        shown_keys = np.zeros(0, dtype=np.int64)
        for k, pos, codes, keys, shape_now in self.states(pick):
            used = np.isfinite(pos[:, 0])
            qpos = np.zeros((n, 3), dtype=np.int64)
            qpos[used] = np.rint((pos[used] - origin) / q).astype(np.int64)
            moved = np.flatnonzero(np.any(qpos != shown_q, axis=1))
            frames["pos"].append(np.column_stack([moved, qpos[moved] - shown_q[moved]]).ravel().tolist())
            shown_q = qpos
            ch = np.flatnonzero(codes != shown_codes)
            frames["state"].append(np.column_stack([ch, codes[ch]]).ravel().tolist())
            shown_codes = codes.copy()
            frames["edges_add"].append(np.setdiff1d(keys, shown_keys, assume_unique=True).tolist())
            frames["edges_del"].append(np.setdiff1d(shown_keys, keys, assume_unique=True).tolist())
            shown_keys = keys
            frames["step"].append(self._step[k])
            frames["t"].append(round(self._t[k], 6))
            frames["coverage"].append(round(cov_all[k], 5))
            frames["connected"].append(round(conn_all[k], 5))
            frames["shape"].append(shape_now)
        chart_idx = np.unique(np.r_[np.linspace(0, r - 1, min(r, _MAX_CHART_POINTS)).round().astype(int),
                                    r - 1])
        shapes = []
        for rec, mesh, _ in self._shapes:
            v = np.rint((mesh["vertices"] - origin) / q).astype(np.int64)
            shapes.append({"record": rec, "vertices": v.ravel().tolist(),
                           "faces": mesh["faces"].ravel().tolist(), "edges": mesh["edges"].ravel().tolist()})
        cfg = base.config
        return {
            "format": "swarm-env-replay/1",
            "title": title,
            "n_slots": int(n),
            "r_sc": float(base.r_sc),
            "dt": float(cfg.dt),
            "seed": self._seed,
            "origin": [float(x) for x in origin],
            "q": q,
            "records": r,
            "stride": stride,
            "frames": frames,
            "chart": {"t": [round(self._t[i], 6) for i in chart_idx],
                      "coverage": [round(cov_all[i], 5) for i in chart_idx],
                      "connected": [round(conn_all[i], 5) for i in chart_idx]},
            "shapes": shapes,
            "final": {"step": self._step[-1], "t": self._t[-1], "coverage": cov_all[-1],
                      "connected": conn_all[-1]},
        }

    def states(self, pick: np.ndarray | None = None):
        """Replay the recording: the full state of each picked record, in order.

        Parameters
        ----------
        pick : (n_records,) bool, optional
            Records to yield (default all).

        Yields
        ------
        k : int
            Record index (0 is the reset).
        pos : (n_slots, 3) float
            Positions; NaN for slots never used. The same array, updated in place.
        codes : (n_slots,) uint8
            :data:`STATE_CODES` (updated in place).
        keys : (e,) int64
            Sorted link keys ``i * n_slots + j`` (i < j).
        shape : int
            Index into :attr:`shapes` of the shape in force.
        """
        n = self.view.n_slots
        pos = np.full((n, 3), np.nan)
        codes = np.zeros(n, dtype=np.uint8)
        keys = np.zeros(0, dtype=np.int64)
        shape_at = {rec: k for k, (rec, *_) in enumerate(self._shapes)}
        shape_now = 0
        for k in range(len(self._t)):
            idx, p = self._dpos[k]
            pos[idx] = p
            idx, c = self._dstate[k]
            codes[idx] = c
            if self._dedges[k] is not None:
                add, rem = self._dedges[k]
                keys = np.union1d(np.setdiff1d(keys, rem, assume_unique=True), add)
            shape_now = shape_at.get(k, shape_now)
            if pick is None or pick[k]:
                yield k, pos, codes, keys, shape_now

    @property
    def shapes(self) -> list[Any]:
        """The shapes of the episode in order (the reset's first, then each ``set_shape``)."""
        return [shape for *_, shape in self._shapes]

    def series(self) -> dict[str, np.ndarray]:
        """Per-record ``step``, ``t``, ``coverage``, ``connected_fraction``, (n_records,) each."""
        return {"step": np.asarray(self._step, dtype=np.int64), "t": np.asarray(self._t),
                "coverage": np.asarray(self._cov), "connected_fraction": np.asarray(self._conn)}

    def write_html(self, path: str | os.PathLike, title: str = "", max_frames: int | None = None,
                   series: Mapping[str, Sequence[float]] | None = None) -> int:
        """Write the recorded episode as one self-contained HTML file.

        Parameters
        ----------
        path : str or PathLike
        title : str
            Shown above the view (default: the env's scenario and seed).
        max_frames, series : optional
            See :meth:`replay_data`.

        Returns
        -------
        int
            The file's size in bytes.
        """
        if not title:
            title = f"swarm-env replay (seed {self._seed})"
        data = self.replay_data(max_frames, title, series)
        # "</" inside a <script> block would end it early; JSON allows the escape "<\/".
        blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
        viewer = resources.files("swarm_env").joinpath("replay_viewer.html").read_text(encoding="utf-8")
        html = viewer.replace("__TITLE__", _html_escape(title)).replace("__REPLAY_DATA__", blob)
        d = os.path.dirname(os.path.abspath(path))
        os.makedirs(d, exist_ok=True)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(html)
        return os.path.getsize(path)

    # ------------------------------------------------------------ internal
    def _clear(self) -> None:
        self._seed: int | None = None
        self._step: list[int] = []
        self._t: list[float] = []
        self._cov: list[float] = []
        self._conn: list[float] = []
        self._dpos: list[tuple[np.ndarray, np.ndarray]] = []
        self._dstate: list[tuple[np.ndarray, np.ndarray]] = []
        self._dedges: list[tuple[np.ndarray, np.ndarray] | None] = []
        self._shapes: list[tuple[int, dict, Any]] = []
        self._pos: np.ndarray | None = None
        self._codes: np.ndarray | None = None
        self._keys: np.ndarray | None = None
        self._net: Any = None
        self._shape: Any = None
        self._lo = np.full(3, np.inf)
        self._hi = np.full(3, -np.inf)


def _html_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")
