"""python experiments/bench_readme.py [--runs 2]

First-call times of the README's Python snippets: each snippet run in a fresh Python process
(imports, tracing, compiling and the computation: what a newcomer pasting it waits for), first
with an empty persistent XLA compilation cache (cold), then again with the cache the first run
filled (warm: JAX's ``jax_compilation_cache_dir``, as ``jaxtrail``'s commands keep it), ``--runs``
times each. Prints each snippet's median seconds cold and warm and their ratio, and the seconds
a bare ``import jax, jaxtrail`` takes in the same way (the floor no cache can lower).
"""

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _seconds(code: str, cache: str) -> float:
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": cache, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[2])
    parser.add_argument("--runs", type=int, default=2, help="runs of each (cold: each in a new empty cache)")
    args = parser.parse_args()
    snippets = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    cases = [("import jax, jaxtrail", "import jax, jaxtrail")]
    cases += [(f"snippet {i} ({s.strip().splitlines()[-1][:48]}...)", s) for i, s in enumerate(snippets)]
    print(f"{'case':64s} {'cold s':>8s} {'warm s':>8s} {'warm/cold':>9s}")
    for name, code in cases:
        cold, warm = [], []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as cache:
                cold.append(_seconds(code, cache))
                warm.append(_seconds(code, cache))
        c, w = statistics.median(cold), statistics.median(warm)
        print(f"{name:64s} {c:8.1f} {w:8.1f} {w / c:9.2f}")


if __name__ == "__main__":
    main()
