"""A GIF of one episode: the map, both camera views, the three probabilities, the gate.

Each decision's images are rendered again from the episode's recorded pose and key
(:func:`jaxtrail.drive.episodes.observation_keys`), so each frame shows what the
classifiers saw. Frames are drawn with OpenCV and written by Pillow, atomically.
"""

from __future__ import annotations

import io as _io

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import io
from jaxtrail.drive.episodes import observation_keys
from jaxtrail.drive.scenery import render_views
from jaxtrail.labels import CLASS_NAMES

_VIEW = 144  # pixels per camera panel
_MAP = 288


def _map_transform(vertices: np.ndarray, size: int):
    lo, hi = vertices.min(axis=0) - 5, vertices.max(axis=0) + 5
    scale = (size - 8) / max(float(np.max(hi - lo)), 1.0)
    centre = (lo + hi) / 2
    return lambda xy: np.stack([size / 2 + (xy[..., 0] - centre[0]) * scale,
                                size / 2 - (xy[..., 1] - centre[1]) * scale], -1).astype(np.int32)


def frames(result, images: np.ndarray, vertices: np.ndarray, title: str, every: int = 2) -> list[np.ndarray]:
    """RGB frames ``[H, W, 3]`` uint8 of an episode (``result``: one
    :class:`EpisodeResult` as NumPy; ``images`` ``[T, 2, h, w, 3]`` the views each decision saw)."""
    to_px = _map_transform(vertices, _MAP)
    base = np.full((_MAP, _MAP, 3), 245, np.uint8)
    cv2.polylines(base, [to_px(vertices)], False, (170, 130, 90), 3, cv2.LINE_AA)
    steps = int(np.sum(result.active))
    out = []
    path = to_px(np.asarray(result.position))
    for t in range(0, steps, every):
        canvas = np.full((_MAP + 40, _MAP + 2 * _VIEW + 24, 3), 255, np.uint8)
        panel = base.copy()
        if t > 0:
            cv2.polylines(panel, [path[:t + 1]], False, (40, 90, 200), 1, cv2.LINE_AA)
        for i in np.flatnonzero(np.asarray(result.intervened[:t + 1])):
            cv2.drawMarker(panel, tuple(int(v) for v in path[i]), (220, 30, 30), cv2.MARKER_TILTED_CROSS, 8, 2)
        cv2.circle(panel, tuple(int(v) for v in path[t]), 4, (20, 20, 20), -1)
        canvas[32:32 + _MAP, 4:4 + _MAP] = panel
        for j, name in enumerate(("ground", "aerial")):
            x = _MAP + 12 + j * (_VIEW + 4)
            canvas[32:32 + _VIEW, x:x + _VIEW] = cv2.resize(images[t, j], (_VIEW, _VIEW),
                                                            interpolation=cv2.INTER_NEAREST)
            cv2.putText(canvas, name, (x, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        probs = np.asarray(result.probs[t])
        for k, name in enumerate(CLASS_NAMES):
            y = 32 + _VIEW + 24 + k * 22
            x = _MAP + 12
            cv2.putText(canvas, name, (x, y + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
            cv2.rectangle(canvas, (x + 40, y), (x + 40 + int(200 * probs[k]), y + 14), (60, 120, 60), -1)
        fused = bool(result.fused[t])
        gate = f"gate: {'FUSED' if fused else 'ground alone'}  latency {float(result.latency_s[t]):.3f} s"
        cv2.putText(canvas, gate, (_MAP + 12, 32 + _VIEW + 24 + 3 * 22 + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (200, 40, 40) if fused else (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(canvas, f"{title}  decision {t + 1}/{steps}  {int(np.sum(result.intervened[:t + 1]))} "
                    f"intervention(s)", (4, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        out.append(canvas)
    return out


def write_gif(path: str, rgb_frames: list[np.ndarray], fps: float = 10.0) -> str:
    """Writes frames as a looping GIF, atomically."""
    from PIL import Image

    if not rgb_frames:
        raise ValueError(f"{path}: no frames to write")
    pictures = [Image.fromarray(f) for f in rgb_frames]
    buffer = _io.BytesIO()
    pictures[0].save(buffer, format="GIF", save_all=True, append_images=pictures[1:],
                     duration=int(1000 / fps), loop=0, optimize=False)
    return io.write_bytes(path, buffer.getvalue())


def write_episode_gif(path: str, *, result, key, course, env, params, meta: dict) -> str:
    """The GIF of one episode: ``result`` its :class:`EpisodeResult` (NumPy, one episode),
    ``key`` its key (the views are rendered again from the recorded poses and
    :func:`jaxtrail.drive.episodes.observation_key`), ``env`` and ``params`` the
    environment it drove."""
    n = int(np.sum(result.active))
    start = jax.jit(env.initial_state)(params)  # one compiled call (op by op it compiled every operation)
    poses = [(start.robot.position, start.robot.yaw, start.drone.position, start.drone.yaw, start.view.s)]
    poses += [(result.position[t], result.yaw[t], result.drone[t], result.drone_yaw[t], result.s[t])
              for t in range(n - 1)]
    stacked = [jnp.asarray(np.stack([np.asarray(p[j], np.float32) for p in poses])) for j in range(5)]
    keys = observation_keys(key, n)
    render = jax.jit(jax.vmap(lambda p, y, dp, dy, s, k: render_views(
        params.scenery, p, y, dp, dy, params.station.height_m, s, k, env.world, flat=env.flat)))
    images = np.asarray(render(*stacked, keys))
    tau = f" @{meta['threshold']:.2f}" if meta["policy"] in ("gated", "grid") else ""
    title = f"{course.name}: {meta['policy']} {meta['combo'] or ''}{tau}"
    return write_gif(path, frames(result, images, np.asarray(course.vertices), title))


__all__ = ["frames", "write_episode_gif", "write_gif"]
