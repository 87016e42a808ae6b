"""Settings for the whole session: strict numerics (Equinox-style) and fast compiles.

XLA's optimisations are off for the whole suite: its fits and trainings are tiny and
compile-bound, and no test compares timings (benchmarks live in ``experiments/``).

Compiled programs are kept in a persistent XLA cache shared by every test process and module
(``.pytest_cache/xla`` under the project; ``JAXTRAIL_TEST_XLA_CACHE=DIR`` moves it, ``=''``
turns it off), so that a second run of the tests skips most compiling (the fast tier: 64 s
against 97 s without it, 2026-12-22). Within one run from an empty cache it gained nothing
measurable (the modules mostly compile programs of their own), and a clean clone (CI) starts
with an empty cache. JAX keys an entry by the program, the compile options and the jaxlib
version, so an entry is never served to a different program; a cap on its size turns on JAX's
file lock, so that processes do not read each other's half-written entries.
"""

import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_disable_most_optimizations", True)

_XLA_CACHE = os.environ.get("JAXTRAIL_TEST_XLA_CACHE",
                            os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".pytest_cache",
                                         "xla"))
if _XLA_CACHE:
    jax.config.update("jax_compilation_cache_dir", _XLA_CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_compilation_cache_max_size", 4 << 30)  # a cap: JAX then locks the folder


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


#: Test modules whose tests take longest (their tests' seconds summed, measured with
#: ``pytest --durations=0`` over the whole suite on a 2-core machine with a cold XLA cache,
#: 2026-12-22, at commit a20d291): they are collected first, longest first, so that the parallel
#: processes (pytest-xdist, one module at a time, ``--no-loadscope-reorder``) start the long poles
#: at once and fill in with the short modules; every other module keeps its place after them. On
#: that run the suite's tests summed 1,496 s and it ran in 12 min 41 s on two processes (9 min 5 s
#: earlier that day with the kept XLA cache warm); the same ordering measured 14 min 14 s against
#: 16 min 42 s in the order of collection, before the rebuilt policies stopped retracing. Later
#: that day (464c8a2, cold) the tests summed 1,253 s, of which XLA's backend compiles took 627 s
#: and tracing and lowering 294 s (jax.monitoring's compile events), over 558 programs of 0.2 s
#: or more; programs compiled again by a later module (served by the persistent cache) saved 22 s.
#: At fa65a6b (cold, 607 tests) they summed 1,217 s: backend compiles 627 s, tracing 167 s,
#: lowering 91 s, 4,675 programs; the whole suite 10 min 22 s.
LONG_POLES = {
    "tests/e2e/test_e2e_pipeline.py": 220,
    "tests/e2e/test_e2e_paper_smoke.py": 210,
    "tests/test_world.py": 155,
    "tests/test_world_terrain.py": 95,
    "tests/test_drive.py": 90,
    "tests/test_drive_policies.py": 70,
    "tests/test_drive_env.py": 70,
    "tests/test_drive_rl.py": 60,
    "tests/e2e/test_e2e_readme.py": 60,
    "tests/cli/test_cli_fuse.py": 45,
    "tests/test_sweep.py": 45,
    "tests/test_fusion_svm.py": 35,
    "tests/test_world_probe.py": 35,
    "tests/test_data_builder.py": 30,
    "tests/test_fusion_softmax.py": 30,
    "tests/test_fusion_head.py": 25,
    "tests/test_models.py": 25,
    "tests/test_estimate.py": 25,
    "tests/test_drive_limited_view.py": 25,
    "tests/test_drive_disturbances.py": 20,
    "tests/test_fusion_dnn.py": 20,
}


def pytest_collection_modifyitems(session, config, items):
    root = config.rootpath
    missing = [path for path in LONG_POLES if not (root / path).is_file()]
    if missing:  # a renamed or removed module: the list would silently stop ordering it
        raise pytest.UsageError(f"tests/conftest.py: LONG_POLES names no such test module(s): {missing}")
    weight = lambda item: LONG_POLES.get(item.path.relative_to(root).as_posix(), 0)
    items.sort(key=lambda item: -weight(item))  # stable: a module's tests keep their order
