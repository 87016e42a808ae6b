"""python experiments/calibrate_world.py --name base [--set yaw_continuum_fraction=0.1 ...] [--out /tmp/calib]

Measures how the two robots' errors relate on the ``quick`` profile for one world: renders
the quick preset's splits with the given world overrides (``jaxtrail.world.iter_split``),
trains the ground and aerial classifiers with the quick training profile as the pipeline
does (``jaxtrail.stages.classifier.fit``), predicts every split, and prints

* single-view accuracies (basic and limited-view test pairs),
* the both-wrong rate on the basic test set, the product of the two error rates (what it
  would be if the errors were independent) and their ratio,
* the oracle ceiling (1 - both-wrong: a fusion head can at best be right when one robot is),
* fusion heads trained on the fusion split (``jaxtrail.fusion.fit_predict``; decision
  SVM and SOFTMAX by default, ``--all-heads`` fits all six of Table 3, one seed each),
* the limited-view side probe (``jaxtrail.world.probe``) on the ground and aerial images
  of every limited-view pair of the three splits.

Thin: the work is the library's. Results go to ``<out>/<name>/summary.json``; rendered
splits and trained runs are cached there, so a rerun with the same name only reprints.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import time

import jax
import numpy as np

from jaxtrail import configs, fusion, train, world
from jaxtrail import contracts
from jaxtrail.stages import classifier as classifier_stage
from jaxtrail.stages import extract
from jaxtrail.world import probe


def render(preset, split: str, seed: int, path: str) -> dict:
    if os.path.isfile(path):
        with np.load(path) as f:
            return {k: f[k] for k in f.files}
    batches = list(world.iter_split(preset, split, seed=seed, batch_size=64))
    arrays = {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    np.savez(path, **arrays)
    return arrays


def predict(run_dir: str, images: np.ndarray, batch: int = 256) -> tuple[np.ndarray, np.ndarray]:
    model, params = contracts.load_classifier(run_dir)
    fn = extract.make_predict(model)
    probs, feats = [], []
    for start in range(0, len(images), batch):
        chunk = images[start:start + batch]
        pad = batch - len(chunk)
        if pad:
            chunk = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)])
        p, f = jax.device_get(fn(params, chunk))
        probs.append(p[:batch - pad])
        feats.append(f[:batch - pad])
    return np.concatenate(probs), np.concatenate(feats)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", required=True)
    parser.add_argument("--set", action="append", default=[], metavar="KNOB=VALUE",
                        help="a WorldConfig override (Python literal), repeatable")
    parser.add_argument("--out", default="/tmp/calib")
    parser.add_argument("--seed", type=int, default=0, help="world seed")
    parser.add_argument("--train-seed", type=int, default=0)
    parser.add_argument("--all-heads", action="store_true",
                        help="every head on both inputs, as Table 3 (default: SVM and SOFTMAX on decisions)")
    args = parser.parse_args(argv)

    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = ast.literal_eval(value)
    preset = world.get_preset("quick", **overrides)
    out = os.path.join(args.out, args.name)
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    data = {s: render(preset, s, args.seed, os.path.join(out, f"{s}.npz")) for s in world.SPLITS}
    print(f"rendered in {time.time() - t0:.0f} s: " + ", ".join(f"{s} {len(d['label'])}" for s, d in data.items()))

    classifier = configs.quick().classifier
    train_cfg, hparams = classifier.train, classifier.hparams()
    preds = {s: {} for s in world.SPLITS}
    for view in train.VIEWS:
        run_dir = os.path.join(out, f"train_{view}")
        t0 = time.time()
        classifier_stage.fit(train_cfg, train.view_data(data["train"], view), run_dir, seed=args.train_seed,
                  hparams=hparams, view=view, progress=False)
        print(f"trained {view} in {time.time() - t0:.0f} s")
        for s in world.SPLITS:
            preds[s][f"{view}_probs"], preds[s][f"{view}_features"] = predict(run_dir, data[s][view])

    test, lv = data["test"], data["test"]["limited_view"]
    np.savez(os.path.join(out, "test_predictions.npz"), ground_probs=preds["test"]["ground_probs"],
             aerial_probs=preds["test"]["aerial_probs"], label=test["label"], alpha_deg=test["alpha_deg"],
             location=test["location"], limited_view=lv)
    label = test["label"]
    g_ok = preds["test"]["ground_probs"].argmax(-1) == label
    a_ok = preds["test"]["aerial_probs"].argmax(-1) == label
    basic = ~lv
    eg, ea = 1 - g_ok[basic].mean(), 1 - a_ok[basic].mean()
    both = float(np.mean(~g_ok[basic] & ~a_ok[basic]))
    summary = {
        "overrides": {k: repr(v) for k, v in overrides.items()},
        "ground_basic": float(g_ok[basic].mean()), "aerial_basic": float(a_ok[basic].mean()),
        "ground_limited": float(g_ok[lv].mean()), "aerial_limited": float(a_ok[lv].mean()),
        "both_wrong": both, "independent": float(eg * ea), "ratio": float(both / max(eg * ea, 1e-9)),
        "oracle": 1 - both,
    }
    train_split = "fusion"
    fit_data = {**preds[train_split], "label": data[train_split]["label"]}
    test_data = {**preds["test"], "label": label}
    combos = [("svm", "decision"), ("softmax", "decision")]
    if args.all_heads:
        combos = [(h, k) for h in ("svm", "softmax", "dnn") for k in ("decision", "feature")]
    key = jax.random.key(0)
    for head, kind in combos:
        scores, *_ = fusion.fit_predict(key, head, fusion.select_inputs(fit_data, kind), fit_data["label"],
                                        fusion.select_inputs(test_data, kind), num_seeds=1)
        pred = scores[0].argmax(-1)
        summary[f"{head}_{kind}_basic"] = float(np.mean(pred[basic] == label[basic]))
        summary[f"{head}_{kind}_limited"] = float(np.mean(pred[lv] == label[lv]))

    # Side probe on every limited-view pair of the three splits.
    lv_all = {k: np.concatenate([data[s][k][data[s]["limited_view"]] for s in world.SPLITS])
              for k in ("ground", "aerial", "label", "location")}
    for view in ("ground", "aerial"):
        summary[f"probe_{view}"], _ = probe.side_probe(lv_all[view], lv_all["label"], lv_all["location"])
    summary["probe_pairs"] = int(lv_all["label"].size)

    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
