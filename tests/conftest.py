"""Settings for the whole session: strict numerics (Equinox-style) and fast compiles.

XLA's optimisations are off for the whole suite: its fits and trainings are tiny and
compile-bound, and no test compares timings (benchmarks live in ``experiments/``).
"""

import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_disable_most_optimizations", True)


import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Each test module's compiled programs are dropped after it.

    Holding every module's programs, the whole suite crashed twice (2026-12-20, jax 0.10.2) with a
    segmentation fault inside XLA:CPU's compiler, late in the run (the world's render tests);
    dropping them after each module, it passed. The cause is not pinned down: with
    ``JAXTRAIL_TEST_MAPS_LOG=FILE`` set, the process's memory maps and resident memory are
    appended to FILE after each module (about 2,100 maps and 2.7 GB at most on that run, far
    from the kernel's limits). It costs some recompiling across modules."""
    yield
    jax.clear_caches()
    gc.collect()
    maps_log = os.environ.get("JAXTRAIL_TEST_MAPS_LOG")
    if maps_log:  # a diagnostic: the process's memory maps and resident memory after each module
        with open("/proc/self/maps") as maps, open("/proc/self/status") as status, open(maps_log, "a") as log:
            rss = next((line.split()[1] for line in status if line.startswith("VmRSS")), "?")
            log.write(f"{sum(1 for _ in maps)} maps, {rss} kB resident\n")
