"""python experiments/dnn_stopping.py --run runs/quick [--epochs 3000] [--seeds 5] [--inputs decision,feature]
    [--out DIR]

When the DNN head's early stop fires on a run's fusion inputs, and how settled its training
error is at the epoch cap (docs/METHOD.md, the fusion heads; :mod:`jaxtrail.fusion.dnn`).
Reads the run's extraction (``extract-*/fusion.npz``, ``test.npz``; the fuse stage's training
split, ``train.npz`` when there is no fusion split) and its ``config.json``'s ``fusion``
section, and trains the DNN as the fuse stage does (the same head, hparams, root key and seed
keys, the seeds vmapped) but with the cap raised to ``--epochs`` and the tolerance set to 0,
so that no member stops: the loss history ``E_0 .. E_epochs`` of every seed is the one the
fuse stage's fit follows until it stops (to float rounding). From it, per input kind and
seed, the first epoch at which each rule below would fire (``w`` = window, ``tol`` the run's):

* ``band``: the head's rule (:func:`jaxtrail.fusion.dnn.stopped_decreasing`), the last
  ``w + 1`` errors within ``tol`` (max - min < tol);
* ``ends``: the window's two ends, ``|E_e - E_{e-w}| < tol``;
* ``no_new_low``: the lowest error of the last ``w`` epochs is not ``tol`` below the lowest
  before them;
* ``means``: the mean error of the last ``w`` epochs is not ``tol`` below the mean of the
  ``w`` before, checked every epoch; ``blocks``: the same checked every ``w`` epochs;
  ``blocks_twice``: ``blocks`` at two block ends in a row;

and ``settled`` (:func:`jaxtrail.fusion.dnn.settled`'s share): ``|mean(last w) - mean(w before)|
/ (E_0 - mean(last w))`` at epochs 20, 30, 50, 100, 200, the run's cap and ``--epochs``; the
cap ends a fit converged when it is below ``TAIL_FRACTION``. Also the spread (max - min) of
the last ``w + 1`` errors and the error at the cap and at ``--epochs``, and each seed's test
accuracy after ``--epochs``. Writes ``DIR/dnn_stopping.json`` (the rows, every tenth error)
and ``DIR/histories.npz`` (every error, ``[seeds, epochs + 1]`` per input kind; default DIR:
the current folder) and prints a table.

Measured 2026-12-22 on the quick run (``jaxtrail reproduce --out runs/quick``; 1,140 fusion
pairs, 5 seeds, ``--epochs 3000``; docs/METHOD.md): ``band`` fired on no decision seed and on
one feature seed (epoch 2,873); ``blocks`` after 50 to 130 (decision) and 70 to 160 (feature)
epochs; ``settled`` at epoch 300 0.06% to 0.43% (decision) and 0.04% to 0.43% (feature).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import configs, contracts, fusion
from jaxtrail.fusion import dnn

RULES = ("band", "ends", "no_new_low", "means", "blocks", "blocks_twice")


def first_epoch(history: np.ndarray, window: int, tol: float, rule: str) -> int | None:
    """The first epoch ``e >= window`` at which ``rule`` fires on ``history`` (``E_0..``), None if never."""
    streak = 0
    for e in range(window, history.shape[0]):
        recent = history[e - window:e + 1]
        if rule == "band":
            fired = recent.max() - recent.min() < tol
        elif rule == "ends":
            fired = abs(recent[-1] - recent[0]) < tol
        elif rule == "no_new_low":
            fired = recent[1:].min() > history[:e - window + 1].min() - tol
        elif rule in ("means", "blocks", "blocks_twice"):
            if e < 2 * window or (rule != "means" and e % window):
                continue
            fired = history[e - 2 * window + 1:e - window + 1].mean() - history[e - window + 1:e + 1].mean() < tol
            if rule == "blocks_twice":
                streak = streak + 1 if fired else 0
                fired = streak >= 2
        else:
            raise ValueError(rule)
        if fired:
            return e
    return None


def settled_share(history: np.ndarray, window: int, e: int) -> float | None:
    """``|mean(E_{e-w+1}..E_e) - mean(E_{e-2w+1}..E_{e-w})| / (E_0 - mean(E_{e-w+1}..E_e))``."""
    if e < 2 * window or e >= history.shape[0]:
        return None
    before, last = history[e - 2 * window + 1:e - window + 1].mean(), history[e - window + 1:e + 1].mean()
    return float(abs(before - last) / (history[0] - last))


def _g(x, spec: str = ".3g") -> str:
    return "n/a" if x is None else format(x, spec)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    parser.add_argument("--run", required=True, help="a run folder (jaxtrail reproduce --out)")
    parser.add_argument("--epochs", type=int, default=3000, help="epochs to train every seed (no early stop)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds (default: the run's fusion.seeds)")
    parser.add_argument("--inputs", default="decision,feature", help="input kinds, comma-separated")
    parser.add_argument("--out", default=".", help="folder for dnn_stopping.json and histories.npz")
    args = parser.parse_args(argv)

    cfg = configs.load(os.path.join(args.run, "config.json"))
    section = cfg.fusion.dnn
    seeds = int(args.seeds or cfg.fusion.seeds)
    extract = sorted(glob.glob(os.path.join(args.run, "extract-*")))
    if not extract:
        raise SystemExit(f"{args.run}: no extract-* folder")
    split_name, train = contracts.read_fit_split(extract[0])
    test = contracts.read_features(extract[0], "test")
    config = section.config()
    head = dnn.head(dnn.DNNConfig(**{**config.__dict__, "max_epochs": int(args.epochs)}))
    hp = section.hparams()._replace(tol=0.0)  # never stops: the whole history
    tol, window, cap = float(section.tol), int(config.window), int(config.max_epochs)
    keys = jax.random.split(jax.random.key(cfg.seed), seeds)  # the fuse stage's seed keys
    at = sorted({e for e in (20, 30, 50, 100, 200, cap, int(args.epochs)) if e <= args.epochs})

    def fit(key, inputs, labels):
        return head.fit_with_info(key, inputs, labels, hp)

    out = {"run": os.path.abspath(args.run), "split": split_name, "pairs": int(train["label"].shape[0]),
           "epochs": int(args.epochs), "seeds": seeds, "tol": tol, "window": window, "cap": cap,
           "learning_rate": float(section.learning_rate), "l2": float(section.l2),
           "tail_fraction": dnn.TAIL_FRACTION, "inputs": {}}
    histories = {}
    for kind in args.inputs.split(","):
        inputs = tuple(jnp.asarray(v) for v in fusion.select_inputs(train, kind))
        test_inputs = tuple(jnp.asarray(v) for v in fusion.select_inputs(test, kind))
        labels = jnp.asarray(train["label"], jnp.int32)
        start = time.perf_counter()
        params, info = jax.block_until_ready(jax.jit(jax.vmap(fit, in_axes=(0, None, None)))(keys, inputs, labels))
        seconds = time.perf_counter() - start
        history = np.asarray(info.loss_history, np.float64)
        histories[kind] = history
        test_acc = np.asarray(jax.vmap(head.predict_labels, in_axes=(0, None))(params, test_inputs)) == test["label"]
        rows = []
        for s in range(seeds):
            h = history[s]
            spread = {e: float(np.ptp(h[e - window:e + 1])) for e in (cap, int(args.epochs)) if window <= e < h.size}
            rows.append({"seed": s, **{rule: first_epoch(h, window, tol, rule) for rule in RULES},
                         "settled": {str(e): settled_share(h, window, e) for e in at},
                         "spread_at_cap": spread.get(cap), "loss_at_cap": float(h[cap]) if cap < h.size else None,
                         "spread_at_end": spread.get(int(args.epochs)), "loss_at_end": float(h[-1]),
                         "test_accuracy_at_end": float(test_acc[s].mean())})
        out["inputs"][kind] = {"seconds": seconds, "rows": rows, "history_every_10": history[:, ::10].round(7).tolist()}
        print(f"{kind} inputs ({split_name} split, {out['pairs']} pairs, {seeds} seeds x {args.epochs} epochs "
              f"in {seconds:.0f} s); first epoch each rule fires (tol {tol:g}, window {window}; - never):")
        print("seed | " + " | ".join(RULES) + f" | spread at {cap} | loss at {cap} | loss at {args.epochs} | "
              + " | ".join(f"settled at {e} (%)" for e in at))
        for r in rows:
            print(f"{r['seed']} | " + " | ".join("-" if r[k] is None else str(r[k]) for k in RULES)
                  + f" | {_g(r['spread_at_cap'])} | {_g(r['loss_at_cap'], '.4f')} | {r['loss_at_end']:.4f} | "
                  + " | ".join(_g(None if r["settled"][str(e)] is None else 100 * r["settled"][str(e)], ".2f")
                               for e in at))
    os.makedirs(args.out, exist_ok=True)
    np.savez(os.path.join(args.out, "histories.npz"), **histories)
    with open(os.path.join(args.out, "dnn_stopping.json"), "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
