"""Settings for the whole session: strict numerics (Equinox-style) and fast compiles.

XLA's optimisations are off for the whole suite: its fits and trainings are tiny and
compile-bound, and no test compares timings (benchmarks live in ``experiments/``).
"""

import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_disable_most_optimizations", True)
