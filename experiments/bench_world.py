"""python experiments/bench_world.py [--baseline 07d085d] [--sizes 48] [--pairs 64] [--repeats 7] [--numpy-pairs 8]

Pairs rendered per second by the renderer of this working tree against the renderer of a
baseline commit (``--baseline``, default 07d085d: the renderer before the speed-up of
docs/PERF.md, "The renderer"), measured in ONE process, for the two jitted, vmapped callers
of ``render_view``:

* ``jaxtrail.world.render_pairs``: the data splits' pairs (flat ground, trees, occluders),
  ``--pairs`` per call;
* ``jaxtrail.drive.scenery.render_views``: the closed loop's two views of a decision on a
  hilly course (``--course``, default zigzag500, its two hills), ``--pairs`` decisions per call.

The baseline's ``jaxtrail/world/{geometry,noise,terrain,render}.py`` are read with
``git show <baseline>:<path>`` into modules of their own (nothing of them stays in the
package); the working tree's ``pairs.py`` and ``drive/scenery.py`` are then executed a second
time against them, so both sides run the same callers, scenes, poses and keys and differ
only by the renderer. Compilation is excluded; the repeats interleave the two sides (their
order alternating), and each side's median rate is reported with the ratio of the medians.
Also prints how far the two sides' images are apart (``tests/helpers.py``'s measures:
share of pixels with a channel off by more than 2 grey levels, max and mean difference),
and, with ``--numpy-pairs`` > 0, the NumPy rendering of the same pairs one at a time
(``jaxtrail.world.reference``, the same shading code run eagerly) as the older baseline.
The machine is shared: read the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxtrail
from jaxtrail import drive, runtime, world
from jaxtrail.world import pairs, reference

ROOT = Path(__file__).resolve().parents[1]
# The renderer's own modules, in import order: the baseline's copies replace these.
RENDERER_MODULES = ("geometry", "noise", "terrain", "render")
DEFAULT_BASELINE = "07d085d"  # the renderer before the speed-up (docs/PERF.md, "The renderer")


@contextlib.contextmanager
def _modules_as(modules: dict):
    """``import jaxtrail.world.<name>`` (and ``from jaxtrail.world import <name>``) give
    ``modules[name]`` inside the block."""
    package = sys.modules["jaxtrail.world"]
    saved = {name: sys.modules[f"jaxtrail.world.{name}"] for name in modules}
    try:
        for name, module in modules.items():
            sys.modules[f"jaxtrail.world.{name}"] = module
            setattr(package, name, module)
        yield
    finally:
        for name, module in saved.items():
            sys.modules[f"jaxtrail.world.{name}"] = module
            setattr(package, name, module)


def _exec_module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def load_baseline(rev: str, folder: Path):
    """The baseline's renderer modules (from git) and the working tree's ``pairs`` and
    ``drive.scenery`` run against them: ``(modules, pairs, scenery)``."""
    modules = {}
    for name in RENDERER_MODULES:
        path = f"jaxtrail/world/{name}.py"
        source = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True)
        target = folder / f"baseline_{name}.py"
        target.write_text(source.stdout)
        with _modules_as(modules):  # its imports of earlier renderer modules get the baseline's
            modules[name] = _exec_module(f"baseline_{name}", target)
    with _modules_as(modules):
        base_pairs = _exec_module("baseline_pairs", ROOT / "jaxtrail/world/pairs.py")
    with _modules_as({**modules, "pairs": base_pairs}):
        base_scenery = _exec_module("baseline_scenery", ROOT / "jaxtrail/drive/scenery.py")
    return modules, base_pairs, base_scenery


def image_difference(a, b, levels: int = 2) -> str:
    """tests/helpers.py's measures of two uint8 image arrays."""
    diff = np.abs(np.asarray(a).astype(np.int16) - np.asarray(b).astype(np.int16))
    return (f"share {100 * np.mean(diff.max(axis=-1) > levels):.4f}% of pixels > {levels} levels, "
            f"max {int(diff.max())}, mean {diff.mean():.5f}")


def _timed(fn):
    start = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - start


def compare(label: str, baseline, current, n: int, repeats: int) -> dict:
    """Compiles both, then ``repeats`` interleaved timings; prints and returns the rates."""
    first = {"baseline": _timed(baseline), "current": _timed(current)}
    seconds = {"baseline": [], "current": []}
    sides = {"baseline": baseline, "current": current}
    for i in range(repeats):
        for side in (("baseline", "current") if i % 2 == 0 else ("current", "baseline")):
            seconds[side].append(_timed(sides[side]))
    rate = {side: n / np.median(s) for side, s in seconds.items()}
    paired = np.median(np.asarray(seconds["baseline"]) / np.asarray(seconds["current"]))
    print(f"{label}: baseline {rate['baseline']:7.1f} pairs/s, current {rate['current']:7.1f} pairs/s "
          f"(medians of {repeats}; batch {n}; first calls {first['baseline']:.1f} s / {first['current']:.1f} s) "
          f"| ratio {rate['current'] / rate['baseline']:.2f}x (median of the paired ratios {paired:.2f}x)", flush=True)
    return rate


def bench_pairs(config, base_pairs, batch: int, repeats: int, numpy_pairs: int) -> None:
    key = jax.random.PRNGKey(config.image_size[0])
    scenes = pairs._sample_scenes(jax.random.split(key, batch), config)
    poses, _ = pairs._sample_poses(jax.random.split(key, batch), scenes, False, jnp.ones(batch), config)
    noise_keys = jax.random.split(key, batch)
    current = lambda: world.render_pairs(scenes, poses, noise_keys, config)
    baseline = lambda: base_pairs.render_pairs(scenes, poses, noise_keys, config)
    size = "x".join(map(str, config.image_size))
    rate = compare(f"render_pairs {size}", baseline, current, batch, repeats)
    new, old = jax.device_get(current()), jax.device_get(baseline())
    for view in ("ground", "aerial"):
        print(f"  {view} images, current against baseline: {image_difference(new[view], old[view])}")
    if numpy_pairs:
        host_scenes, host_poses = jax.device_get((scenes, poses))
        noises = [np.asarray(jax.random.normal(noise_keys[i], (2, *config.image_size, 3))) for i in range(numpy_pairs)]
        take = lambda tree, i: jax.tree.map(lambda x: np.asarray(x[i]), tree)
        start = time.perf_counter()
        for i in range(numpy_pairs):
            reference.render_pair_numpy(take(host_scenes, i), take(host_poses, i), noises[i], config)
        numpy_rate = numpy_pairs / (time.perf_counter() - start)
        print(f"  NumPy (current shading code, eager, one pair at a time): {numpy_rate:.1f} pairs/s; "
              f"current JAX / NumPy {rate['current'] / numpy_rate:.1f}x")


def bench_views(config, base_scenery, course_name: str, batch: int, repeats: int) -> None:
    course = drive.course(course_name)
    scenery = drive.course_scenery(jax.random.key(0), course, config)
    flat = not course.hills.shape[0]
    s = jnp.linspace(15.0, float(course.length_m) - 15.0, batch)
    index = jnp.floor(s).astype(jnp.int32)
    xy = course.vertices[index]
    step = course.vertices[index + 1] - xy
    yaw = jnp.arctan2(step[:, 1], step[:, 0])
    drone_xy = xy - 0.5 * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], axis=-1)
    keys = jax.random.split(jax.random.key(1), batch)

    def renderer(module):
        one = lambda p, y, d, si, k: module.render_views(scenery, p, y, d, y, jnp.float32(4.0), si, k, config, flat=flat)
        call = jax.jit(jax.vmap(one))
        return lambda: call(xy, yaw, drone_xy, s, keys)

    baseline, current = renderer(base_scenery), renderer(drive.scenery)
    size = "x".join(map(str, config.image_size))
    compare(f"scenery.render_views {size} ({course_name}, {'flat' if flat else f'{course.hills.shape[0]} hills'}, "
            f"{scenery.scene.tree_xy.shape[0]} trees)", baseline, current, batch, repeats)
    new, old = np.asarray(current()), np.asarray(baseline())
    for i, view in enumerate(("ground", "aerial")):
        print(f"  {view} images, current against baseline: {image_difference(new[:, i], old[:, i])}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[2])
    parser.add_argument("--baseline", default=DEFAULT_BASELINE, help="the commit whose renderer is the baseline")
    parser.add_argument("--sizes", type=int, nargs="+", default=[48], help="square image sizes (48: the quick profile)")
    parser.add_argument("--pairs", type=int, default=64, help="pairs (decisions) per call; a quarter above 96 px")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--numpy-pairs", type=int, default=8, help="pairs rendered by the NumPy reference (0: none)")
    parser.add_argument("--course", default="zigzag500", help="the closed loop's course for render_views")
    args = parser.parse_args()

    rev = subprocess.run(["git", "rev-parse", "--short", args.baseline], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    print(f"JAX {jax.__version__}, jaxlib {runtime.jaxlib_version()}, {jax.devices()}; jaxtrail XLA:CPU flags "
          f"{'active' if runtime.active() else 'NOT active'}: {os.environ.get('XLA_FLAGS', '')!r}")
    try:
        from threadpoolctl import threadpool_info

        print("NumPy BLAS: " + ", ".join(f"{i['internal_api']} {i.get('architecture', '')} ({i['num_threads']} threads)"
                                         for i in threadpool_info()))
    except ImportError:
        print("NumPy BLAS: threadpoolctl not installed")
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the start; jaxtrail {jaxtrail.__file__}")
    print(f"baseline: {rev}'s jaxtrail/world/{{{','.join(RENDERER_MODULES)}}}.py; current: this working tree")
    with tempfile.TemporaryDirectory() as folder:
        _, base_pairs, base_scenery = load_baseline(rev, Path(folder))
        for size in args.sizes:
            config = dataclasses.replace(world.default_config(), image_size=(size, size))
            batch = args.pairs if size <= 96 else max(8, args.pairs // 4)
            bench_pairs(config, base_pairs, batch, args.repeats, args.numpy_pairs)
            bench_views(config, base_scenery, args.course, batch, args.repeats)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
