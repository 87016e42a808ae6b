"""Robustness of a finished run to world conditions: ground, aerial and the gated system
over a grid of sensor noise x shadows (or any :data:`jaxtrail.world.SWEEPABLE_KNOBS`).

Run by ``experiments/robustness.py``. One call per stage: the same test pairs are rendered
under every grid point in one vmapped call (:func:`jaxtrail.world.sample_pairs_over`);
each classifier of the run scores every image in one jitted call; a SOFTMAX decision-fusion
head, fitted on the run's fusion split, fuses them in one call; the gate uses the run's
eq. 7 threshold. Writes ``robustness.json`` and ``robustness.png`` into ``out_dir``.
"""

from __future__ import annotations

import logging
import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxtrail import configs, contracts, fusion, gate, io, models, world

_log = logging.getLogger(__name__)


def run_robustness(run: str, out_dir: str, *, knobs: dict, pairs: int = 400, seed: int = 0,
                   log=_log.info) -> dict:
    """Accuracy of ground, aerial and the gated fused system at every grid point of ``knobs``."""
    from jaxtrail import figures

    config_path = os.path.join(run, "config.json")
    world_cfg = configs.load(config_path).world if os.path.isfile(config_path) else world.default_config()
    threshold = float(contracts.read_threshold(contracts.stage_folder(run, "threshold"))["threshold"])
    rendered = world.sample_pairs_over(jax.random.key(seed), pairs, knobs, world_cfg)
    grid_size = int(rendered["label"].shape[0])
    labels = np.asarray(rendered["label"]).reshape(-1)
    probs = {}
    for view in ("ground", "aerial"):
        model, params = contracts.load_classifier(contracts.stage_folder(run, f"train_{view}"))
        images = jnp.asarray(rendered[view]).reshape((-1,) + rendered[view].shape[2:])
        classify = jax.jit(lambda p, x, m=model: m.apply(p, models.prepare_images(x, m.image_size))[1]["probs"])
        probs[view] = np.asarray(classify(params, images))
    _, fit_split = contracts.read_fit_split(contracts.stage_folder(run, "extract"))
    head = fusion.make("softmax")
    head_params = jax.jit(head.fit)(jax.random.key(seed), fusion.select_inputs(fit_split, "decision"),
                                    jnp.asarray(fit_split["label"]))
    fused = np.asarray(head.predict_labels(head_params, (probs["ground"], probs["aerial"])))
    gated = np.asarray(gate.gated_predictions(probs["ground"], fused, jnp.float32(threshold)))
    sent = np.asarray(gate.fuse_mask(gate.confidence(probs["ground"]), jnp.float32(threshold)))
    per_point = lambda x: np.asarray(x, np.float64).reshape(grid_size, pairs).mean(axis=1)
    correct = lambda pred: per_point(pred == labels)
    rows = []
    for g in range(grid_size):
        rows.append({**{k: np.asarray(v[g]).tolist() for k, v in rendered["knobs"].items()},
                     "ground": float(correct(probs["ground"].argmax(1))[g]),
                     "aerial": float(correct(probs["aerial"].argmax(1))[g]),
                     "fused_always": float(correct(fused)[g]),
                     "gated": float(correct(gated)[g]),
                     "fusion_rate": float(per_point(sent)[g])})
    summary = {"run": os.path.abspath(run), "knobs": list(knobs), "pairs_per_point": pairs, "threshold": threshold,
               "head": "softmax_decision (fitted on the run's fusion split)", "rows": rows}
    os.makedirs(out_dir, exist_ok=True)
    io.write_json(os.path.join(out_dir, "robustness.json"), summary)
    figures.plot_robustness(summary, os.path.join(out_dir, "robustness.png"))
    log(f"robustness: {grid_size} grid points x {pairs} pairs; wrote {out_dir}/robustness.json, robustness.png")
    return summary


__all__ = ["run_robustness"]
