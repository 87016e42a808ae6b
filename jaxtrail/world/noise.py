"""Procedural value noise in world coordinates, written once for NumPy and jax.numpy.

Every function takes the array module ``xp`` first, so the jitted renderer and the
NumPy reference renderer (the benchmark's baseline) run the same arithmetic. Noise is
a function of world position and a per-scene seed only, so the ground and the aerial
camera see one consistent texture.
"""

from __future__ import annotations

import numpy as np

_M1, _M2, _M3 = 0x8DA6B343, 0xD8163841, 0xCB1AB31F
_A1, _A2 = 0x2C1B3C6D, 0x297A2D39


def hash2(xp, ix, iy, seed):
    """A uint32 lattice hash of integer coordinates, mapped to floats in [0, 1)."""
    u32 = xp.uint32
    with np.errstate(over="ignore"):  # uint32 arithmetic wraps on purpose
        h = (ix.astype(u32) * u32(_M1)) ^ (iy.astype(u32) * u32(_M2)) ^ (seed.astype(u32) * u32(_M3))
        h = h ^ (h >> u32(15))
        h = h * u32(_A1)
        h = h ^ (h >> u32(12))
        h = h * u32(_A2)
        h = h ^ (h >> u32(15))
    return (h >> u32(8)).astype(xp.float32) * xp.float32(1.0 / (1 << 24))


def value_noise(xp, seed, x, y):
    """Smoothly interpolated lattice noise in [0, 1) at float coordinates ``x``, ``y``."""
    fx0 = xp.floor(x)
    fy0 = xp.floor(y)
    ix = fx0.astype(xp.int32)
    iy = fy0.astype(xp.int32)
    tx = x - fx0
    ty = y - fy0
    tx = tx * tx * (3.0 - 2.0 * tx)
    ty = ty * ty * (3.0 - 2.0 * ty)
    n00 = hash2(xp, ix, iy, seed)
    n10 = hash2(xp, ix + 1, iy, seed)
    n01 = hash2(xp, ix, iy + 1, seed)
    n11 = hash2(xp, ix + 1, iy + 1, seed)
    top = n00 + (n10 - n00) * tx
    bottom = n01 + (n11 - n01) * tx
    return top + (bottom - top) * ty


def fbm(xp, seed, x, y, octaves: int = 3):
    """Fractal sum of ``octaves`` value-noise layers, normalised to [0, 1)."""
    total = 0.0
    norm = 0.0
    amplitude = 1.0
    frequency = 1.0
    for octave in range(octaves):  # static, small: unrolled on purpose
        total = total + amplitude * value_noise(xp, seed + np.uint32(101 * (octave + 1)),
                                                x * frequency, y * frequency)
        norm += amplitude
        amplitude *= 0.5
        frequency *= 2.03
    return total / norm


def smoothstep(xp, edge0, edge1, x):
    t = xp.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
