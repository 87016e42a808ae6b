"""Section ``deviations``: the numbers behind the report's list of deviations from the papers.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` and the ``threshold_choice`` section;
``render`` only the results.
"""

from __future__ import annotations

import numpy as np

from jaxtrail import paper
from jaxtrail.report.context import RunData
from jaxtrail.report.format import frac, ms, num


def compute(run: RunData, choice: dict) -> dict:
    """The numbers behind the report's list of deviations from the papers."""
    predictions, fusion_split, manifest = run.inputs.predictions, run.inputs.fusion_split, run.inputs.manifest
    meta, latency = run.inputs.meta or {}, run.inputs.latency
    n_test = int(np.asarray(predictions["label"]).shape[0])
    n_fusion = int(np.asarray(fusion_split["label"]).shape[0]) if fusion_split is not None else None
    link = (latency or {}).get("link")
    models = {view: str(info.get("model", {}).get("name", "?")) for view, info in ((meta or {}).get("models")
                                                                                   or {}).items()}
    return {
        "train_split": (manifest or {}).get("train_split"),
        "n_fusion": n_fusion, "n_test": n_test,
        "fusion_to_test": num(n_fusion / n_test) if n_fusion else None,
        "paper_fusion_ratio": [6, 4],
        "smoothing": choice["smoothing"], "threshold": choice["chosen"], "threshold_exact": choice["chosen_exact"],
        "link": link, "bandwidth_mbps": num(link["bandwidth_bps"] / 1e6) if link else None, "models": models,
        "dnn": dict(paper.DNN_HPARAMS),
        "effective_lambda": num(paper.DNN_HPARAMS["lambda"] * n_fusion) if n_fusion else None,
        "alexnet": dict(paper.ALEXNET),
    }


def render(results) -> str:
    d = results["deviations"]
    models = ", ".join(f"{v} ({k})" for k, v in d["models"].items()) or "not recorded"
    link = d["link"]
    ratio = (f"{d['n_fusion']} fusion-split pairs against {d['n_test']} test pairs (ratio "
             f"{frac(d['fusion_to_test'], 2)}; DL-Cooper's fusion heads use a train:test ratio of "
             f"{d['paper_fusion_ratio'][0]}:{d['paper_fusion_ratio'][1]})"
             if d["n_fusion"] else f"{d['n_test']} test pairs")
    dnn, alexnet = d["dnn"], d["alexnet"]
    items = [
        f"- **Held-out fusion split.** The heads train on the `{d['train_split']}` split, which the classifiers "
        f"never saw, and are tested on the test split: {ratio}. The papers do not say which images their fusion "
        "heads were trained on; training them on the classifiers' own training images would feed them "
        "over-confident probabilities.",
        "- **DNN loss.** The four-layer DNN averages the classification loss over samples where the papers' "
        f"eq. 2 sums it, so the papers' lambda = {dnn['lambda']:g} acts on a mean: against a summed loss the "
        "effective lambda is lambda x n"
        + (f" = {d['effective_lambda']:.3g} for the {d['n_fusion']} training pairs" if d["n_fusion"] else "")
        + f", and the learning rate {dnn['learning_rate']:g} applies to the mean gradient.",
        "- **Input standardisation.** The DNN standardises each input with the training split's mean and "
        f"standard deviation (the papers do not say; the {alexnet['feature_dim']} FC7 values and the "
        f"{alexnet['decision_dim']} probabilities have very different scales). The SVM and SOFTMAX see the raw "
        "values.",
        f"- **Eq. 7 smoothing.** The threshold maximises eq. 7 with {d['smoothing']} added to each count, "
        "among the thresholds that send some but not all of the correct and of the wrong ground decisions "
        f"(t = {frac(d['threshold'], 2)}; eq. 7 as written picks {frac(d['threshold_exact'], 2)}).",
        ("- **Modelled link.** The link between the robots is a model, not a measurement: "
         f"{frac(d['bandwidth_mbps'], 1)} Mbit/s and a {ms(link['round_trip_s'])} round trip "
         f"({link['value_bytes']} bytes per value). The papers measured Wi-Fi to a cloud server."
         if link else "- **Link.** No latency was measured in this run."),
        "- **Synthetic world.** The images are rendered by jaxtrail's own trail world (trees, canopies, "
        "shadows, lighting and camera geometry after SF-Cooper's setup), not the papers' forest footage; "
        "accuracies compare settings, not implementations.",
        f"- **Classifiers.** This profile uses {models}; the papers train AlexNet on images rescaled to "
        f"{alexnet['input_size']} x {alexnet['input_size']} (the `paper` profile).",
    ]
    return "\n".join(["## Deviations from the papers", "", *items])
