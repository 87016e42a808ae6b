"""A PNG mosaic of pairs: each ground image above its aerial partner, captioned."""

from __future__ import annotations

import cv2
import numpy as np

from jaxtrail import io
from jaxtrail.labels import CLASS_NAMES

_CAPTION_H = 14


def _upscale(image: np.ndarray, cell: int) -> np.ndarray:
    return cv2.resize(image, (cell, cell * image.shape[0] // image.shape[1]), interpolation=cv2.INTER_NEAREST)


def mosaic(ground: np.ndarray, aerial: np.ndarray, label: np.ndarray, alpha_deg: np.ndarray,
           limited_view: np.ndarray, *, columns: int = 8, cell: int = 160,
           predicted: dict | None = None) -> np.ndarray:
    """Tiles pairs into one RGB uint8 image.

    Args:
      ground, aerial: ``UInt8[Array, "n h w 3"]``.
      label: int [n]; alpha_deg: float [n]; limited_view: bool [n].
      columns: pairs per row. cell: width in pixels of one tile.
      predicted: optional ``{name: int [n]}`` predictions, captioned under the pair.

    Returns:
      ``UInt8[Array, "H W 3"]`` RGB.
    """
    n = ground.shape[0]
    if n == 0:
        raise ValueError("mosaic: no pairs to draw")
    rows = -(-n // columns)
    lines = 2 + (len(predicted) if predicted else 0)
    g0 = _upscale(ground[0], cell)
    tile_h = 2 * g0.shape[0] + lines * _CAPTION_H + 6
    canvas = np.full((rows * tile_h, columns * (cell + 4), 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for i in range(n):
        r, c = divmod(i, columns)
        y0, x0 = r * tile_h, c * (cell + 4)
        g = _upscale(ground[i], cell)
        a = _upscale(aerial[i], cell)
        canvas[y0:y0 + g.shape[0], x0:x0 + cell] = g
        canvas[y0 + g.shape[0]:y0 + 2 * g.shape[0], x0:x0 + cell] = a
        y = y0 + 2 * g.shape[0] + _CAPTION_H - 3
        mark = " LIMITED" if limited_view[i] else ""
        colour = (200, 0, 0) if limited_view[i] else (0, 0, 0)
        cv2.putText(canvas, f"{CLASS_NAMES[int(label[i])]} a={float(alpha_deg[i]):+.0f}{mark}",
                    (x0 + 2, y), font, 0.4, colour, 1, cv2.LINE_AA)
        cv2.putText(canvas, "top: ground  bottom: aerial", (x0 + 2, y + _CAPTION_H), font, 0.3,
                    (90, 90, 90), 1, cv2.LINE_AA)
        for j, (name, pred) in enumerate((predicted or {}).items()):
            ok = int(pred[i]) == int(label[i])
            cv2.putText(canvas, f"{name}: {CLASS_NAMES[int(pred[i])]}", (x0 + 2, y + (j + 2) * _CAPTION_H),
                        font, 0.4, (0, 120, 0) if ok else (200, 0, 0), 1, cv2.LINE_AA)
    return canvas


def write_png(path: str, rgb: np.ndarray) -> str:
    """Writes an RGB image atomically (temporary file in the same folder, then rename)."""
    ok, encoded = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"could not encode PNG for {path}")
    return io.write_bytes(path, encoded.tobytes())


def write_preview(path: str, n: int, config, *, seed: int = 0, limited_view_fraction: float = 0.25,
                  pairs_per_location: int = 4, columns: int = 8) -> dict:
    """Samples ``n`` pairs of world ``config`` and writes their :func:`mosaic` to ``path`` (PNG).

    Args:
      path: the PNG file to write.
      n: pairs to draw (>= 1).
      config: the :class:`jaxtrail.world.WorldConfig` to render.
      seed: seed of the sampled pairs.
      limited_view_fraction: share of pairs drawn as limited-view poses.
      pairs_per_location: pairs sharing one scene.
      columns: most pairs per row of the mosaic.

    Returns:
      ``{"path", "n", "image_size", "label_counts" (ML, GS, MR), "limited_view"}``.
    """
    import jax

    from jaxtrail.world import config as world_config
    from jaxtrail.world import pairs as world_pairs

    if n < 1:
        raise ValueError(f"n: must be >= 1, got {n}")
    world_config.validate(config)
    drawn = jax.device_get(world_pairs.sample_pairs(jax.random.PRNGKey(seed), n, config,
                                                    pairs_per_location=pairs_per_location,
                                                    limited_view_fraction=limited_view_fraction))
    image = mosaic(drawn["ground"], drawn["aerial"], drawn["label"], drawn["alpha_deg"], drawn["limited_view"],
                   columns=min(columns, n))
    write_png(path, image)
    return {"path": path, "n": n, "image_size": tuple(config.image_size),
            "label_counts": np.bincount(drawn["label"], minlength=len(CLASS_NAMES)).tolist(),
            "limited_view": int(drawn["limited_view"].sum())}
