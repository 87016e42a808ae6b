"""``jaxtrail analyze``: the accuracy/threshold surface, the theorem tables, eq. 7.

Reads a fusion stage's output (``PRED_DIR/manifest.json`` and ``PRED_DIR/test.npz``,
docs/CONTRACTS.md) and writes, atomically, into ``--out``:

* ``surface.json``: accuracy over thresholds x limited-view locations for every combo
  and seed, and the gate's and Theorem 1's quantities (``jaxtrail.surface.Surface``);
* ``theorems.json``: the Theorem 1 table (basic set and all locations) and the
  Theorem 2 table for the given latencies;
* ``threshold.json``: DL-Cooper's eq. 7 curve and the threshold it picks.

The work is ``jaxtrail.surface.analyze_predictions``; this file only does I/O.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

OUTPUT_FILES = ("surface.json", "theorems.json", "threshold.json")


def parse_thresholds(text: str) -> np.ndarray:
    """``"START:STOP:STEP"`` (STOP included) or a comma-separated list of numbers."""
    try:
        if ":" in text:
            start, stop, step = (float(part) for part in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            return np.round(start + step * np.arange(count), 9)
        values = np.asarray([float(part) for part in text.split(",") if part.strip()])
        if values.size == 0:
            raise ValueError
        return values
    except ValueError:
        raise ValueError(
            f"--thresholds: expected START:STOP:STEP with STEP > 0 and STOP >= START, or a list "
            f"like 0.7,0.8,0.9; got {text!r}"
        ) from None


def load_predictions(pred_dir: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict | None]:
    """Loads ``test.npz`` (no pickles) and ``manifest.json`` (None if absent)."""
    pred_dir = Path(pred_dir)
    from jaxtrail import atomic

    npz_path = pred_dir / "test.npz"
    if not npz_path.is_file():
        raise FileNotFoundError(f"--predictions: {npz_path} does not exist")
    arrays = atomic.read_npz(npz_path)
    manifest_path = pred_dir / "manifest.json"
    manifest = None
    if manifest_path.is_file():
        try:
            manifest = json.loads(manifest_path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{manifest_path}: not valid JSON ({err})") from None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("combos", []), list):
            raise ValueError(f"{manifest_path}: expected an object with a 'combos' list")
    return arrays, manifest


def write_json_atomic(path: Path, payload) -> None:
    """Writes compact strict JSON atomically (temporary file beside ``path``, then rename)."""
    from jaxtrail import atomic

    atomic.write_json(path, payload, allow_nan=False, separators=(",", ":"))


def analyze_dir(pred_dir, out_dir, *, thresholds=None, ground_latency_s: float = 0.18,
                fusion_latency_s: float = 1.92, log=print) -> dict:
    """Analyses ``pred_dir`` and writes the three JSON files into ``out_dir``; returns them."""
    from jaxtrail import surface  # imported here so `jaxtrail --help` stays fast

    arrays, manifest = load_predictions(pred_dir)
    result = surface.analyze_predictions(
        arrays,
        manifest,
        thresholds=thresholds,
        ground_latency_s=ground_latency_s,
        fusion_latency_s=fusion_latency_s,
    )
    out = Path(out_dir)
    for name, key in zip(OUTPUT_FILES, ("surface", "theorems", "threshold")):
        write_json_atomic(out / name, result[key])
    combos = result["surface"]["combos"]
    n_locations = result["surface"]["n_locations"]
    log(f"analyze: {len(combos)} combos, {len(result['surface']['thresholds'])} thresholds, "
        f"{n_locations} limited-view locations -> {out}")
    for combo in combos:
        mean = np.asarray(combo["accuracy_mean"], dtype=float)
        log(f"  {combo['name']}: accuracy at the largest threshold {mean[-1, 0]:.4f} (basic), "
            f"{mean[-1, -1]:.4f} (basic + {n_locations} locations)")
    log(f"  eq. 7 threshold (basic set): {result['threshold']['basic']['best_threshold']:.4f}")
    return result


def run(args: argparse.Namespace) -> int:
    thresholds = parse_thresholds(args.thresholds) if args.thresholds else None
    analyze_dir(args.predictions, args.out, thresholds=thresholds, ground_latency_s=args.ground_latency,
                fusion_latency_s=args.fusion_latency)
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "analyze",
        help="accuracy/threshold surface, Theorems 1 and 2, eq. 7 threshold, as JSON",
        description="The accuracy/threshold surface, the Theorem 1 and 2 tables and DL-Cooper's eq. 7 "
        "curve of a fusion stage's test predictions, written as JSON.",
    )
    parser.add_argument("--predictions", required=True, metavar="PRED_DIR",
                        help="output folder of `jaxtrail fuse` (manifest.json, test.npz)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the JSON files")
    parser.add_argument("--thresholds", default=None, metavar="SPEC",
                        help="START:STOP:STEP (STOP included) or a list a,b,c; default 0:1:0.01")
    parser.add_argument("--ground-latency", type=float, default=0.18, metavar="SECONDS",
                        help="l_g for the Theorem 2 table (default: the paper's 0.18 s)")
    parser.add_argument("--fusion-latency", type=float, default=1.92, metavar="SECONDS",
                        help="l_f for the Theorem 2 table (default: the paper's 1.92 s)")
    parser.set_defaults(func=run)
