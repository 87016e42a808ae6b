"""Hilly terrain (``jaxtrail.world.terrain``): flat worlds unchanged, the height field,
the ray march, the cameras riding the terrain, and rendering with hills."""

import hashlib

import jax
import numpy as np

from jaxtrail import world

# sha256 of the world's bytes before terrain existed (this suite's XLA flags, conftest):
# a flat world (``hills=None``) must render exactly as it did.
GOLDEN_SAMPLE_GROUND = "110cf93fc68c1ddfaf18722b3c536aac9cc692e10eec9ae98d8ceb804c9693dc"
GOLDEN_SAMPLE_AERIAL = "254b104c8e4021fa7be7f4423aa8bef64c4d19a3e5ee77dbc6ed3559030c3cdd"
GOLDEN_SPLIT_GROUND = "1443ad624bb5211e7602b294098807ded9a7b0adabcc31f8d30cca868f976856"
GOLDEN_SPLIT_AERIAL = "bed3be123a1a87f09432b3f5cc6d053e9c680d9c2c6c02ce20125374b68f7cfa"


def _sha(images) -> str:
    return hashlib.sha256(np.ascontiguousarray(images).tobytes()).hexdigest()


def test_flat_world_bytes_are_unchanged():
    sample = jax.device_get(world.sample_pairs(jax.random.PRNGKey(0), 8))
    assert (_sha(sample["ground"]), _sha(sample["aerial"])) == (GOLDEN_SAMPLE_GROUND, GOLDEN_SAMPLE_AERIAL)
    batch = next(world.iter_split("quick", "test"))
    assert (_sha(batch["ground"]), _sha(batch["aerial"])) == (GOLDEN_SPLIT_GROUND, GOLDEN_SPLIT_AERIAL)
