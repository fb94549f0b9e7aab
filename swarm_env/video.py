"""Animations (GIF or MP4) of a recorded episode, drawn with the fast matplotlib renderer.

:func:`write_video` replays a :class:`~swarm_env.wrappers.RecordReplay`
recording: ``fps * duration`` frames evenly spread over the episode, each the
picture of :class:`~swarm_env.rendering.SwarmArtists` (the paper's figures:
shape, ARs by state, links, paths so far). GIFs are written with Pillow (a
matplotlib dependency); MP4 (H.264) needs the ``imageio-ffmpeg`` wheel, which
bundles ffmpeg (``pip install 'swarm-env[video]'``).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["write_video", "check_video_options", "VIDEO_FORMATS"]

VIDEO_FORMATS = (".gif", ".mp4")
_PATH_SAMPLES_PER_FRAME = 4  # path vertices per video frame: smoother paths than the frames alone


def _frames(replay: Any, n_frames: int, size: tuple[int, int], title: str):
    """Yield ``n_frames`` (H, W, 3) uint8 frames of ``replay`` (a RecordReplay), in order."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .rendering import SwarmArtists

    r = replay.n_records
    frame_at = np.unique(np.linspace(0, r - 1, n_frames).round().astype(int))
    samples = np.unique(np.r_[np.linspace(0, r - 1, min(r, _PATH_SAMPLES_PER_FRAME * n_frames))
                              .round().astype(int), frame_at])
    pick = np.zeros(r, dtype=bool)
    pick[samples] = True
    is_frame = np.zeros(r, dtype=bool)
    is_frame[frame_at] = True
    dpi = 100
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    art = SwarmArtists(fig.add_subplot(projection="3d"))
    series = replay.series()
    shapes = replay.shapes
    n = replay.view.n_slots
    history: list[np.ndarray] = []
    first: np.ndarray | None = None
    for k, pos, codes, keys, shape in replay.states(pick):
        history.append(pos.copy())
        if first is None:
            first = pos.copy()
        if not is_frame[k]:
            continue
        alive = (codes == 1) | (codes == 2) | (codes == 4)
        trails = np.asarray(history)
        # ARs whose position changed since the reset: their path so far is drawn.
        with np.errstate(invalid="ignore"):
            moved = alive & np.any(np.abs(pos - first) > 0, axis=1)
        edges = np.column_stack([keys // n, keys % n])
        label = f"t = {series['t'][k]:.0f} s   coverage {series['coverage'][k]:.3f}"
        art.update(shapes[shape], np.nan_to_num(pos), alive, codes == 2, codes == 3, edges,
                   np.nan_to_num(trails), moved, title=f"{title}\n{label}" if title else label)
        canvas.draw()
        yield np.asarray(canvas.buffer_rgba())[..., :3].copy()


def check_video_options(path: str | os.PathLike, fps: float, duration: float,
                        size: tuple[int, int] = (640, 480)) -> str:
    """Validate :func:`write_video`'s options (before an episode is run for them).

    Returns
    -------
    str
        The file's extension, ``.gif`` or ``.mp4``.
    """
    ext = os.path.splitext(str(path))[1].lower()
    if ext not in VIDEO_FORMATS:
        raise ValueError(f"video file {str(path)!r} is invalid: allowed extensions {VIDEO_FORMATS}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps={fps!r} is invalid: allowed a number > 0")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} is invalid: allowed a number > 0")
    w, h = (int(s) for s in size)
    if ext == ".mp4" and (w % 2 or h % 2):
        raise ValueError(f"size={size!r} is invalid for MP4: allowed even width and height")
    if ext == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ImportError("MP4 needs the imageio-ffmpeg package: pip install 'swarm-env[video]' "
                              "(or write a .gif)") from None
    return ext


def write_video(replay: Any, path: str | os.PathLike, fps: float = 15.0, duration: float = 10.0,
                size: tuple[int, int] = (640, 480), title: str = "") -> int:
    """Write an animation of a recorded episode.

    Parameters
    ----------
    replay : RecordReplay
        The wrapper that recorded the episode.
    path : str or PathLike
        ``.gif`` or ``.mp4``.
    fps : float
        Frames per second of the animation (> 0); a GIF stores frame delays in
        1/100 s, so its rate is rounded to that.
    duration : float
        Length of the animation in seconds (> 0); the episode is spread over
        ``round(fps * duration)`` frames (fewer if it has fewer recorded states).
    size : (width, height) int
        Frame size in pixels (even numbers for MP4).
    title : str
        First line of each frame's title.

    Returns
    -------
    int
        Frames written.
    """
    ext = check_video_options(path, fps, duration, size)
    if replay.n_records == 0:
        raise RuntimeError("nothing recorded: call reset() first")
    w, h = (int(s) for s in size)
    n_frames = max(1, min(replay.n_records, int(round(fps * duration))))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    frames = _frames(replay, n_frames, (w, h), title)
    if ext == ".gif":
        from PIL import Image

        # Palette images: a third of the memory of RGB frames until the GIF is saved.
        images = [Image.fromarray(f).quantize(colors=255, method=Image.Quantize.FASTOCTREE) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0,
                       optimize=False)
        return len(images)
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", quality=7, macro_block_size=2)
    writer.send(None)  # the generator's first send starts ffmpeg
    count = 0
    try:
        for f in frames:
            writer.send(np.ascontiguousarray(f))
            count += 1
    finally:
        writer.close()
    return count
