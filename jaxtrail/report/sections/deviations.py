"""Section ``deviations``: the numbers behind the report's list of deviations from the papers.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` and the ``threshold_choice`` section;
``render`` only the results.
"""

from __future__ import annotations

import numpy as np

from jaxtrail import paper
from jaxtrail.report.context import RunData
from jaxtrail.report.format import frac, ms, num, pct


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
        "world": _world(run.inputs.world),
        "drive": _drive((run.inputs.drive or {}).get("config")),
    }


#: The world's knobs that shape which pairs each robot gets wrong (jaxtrail/world/config.py).
WORLD_KNOBS = ("label_margin_deg", "shadow_density", "trail_width_range", "exposure_sigma", "bush_probability",
               "bush_radius_range", "leaf_probability", "leaf_radius_range", "yaw_offsets_deg", "yaw_jitter_deg",
               "limited_view_yaw_deg", "limited_view_aerial", "limited_view_max_trail_pixels")
DRIVE_KNOBS = ("yaw_gain", "speed_gain", "min_speed", "turn_slowdown", "max_cycle_s", "margin_m",
               "max_heading_error_deg", "width_m", "heading_hold_s", "disturbance_rate", "disturbance_deg")


def _world(world) -> dict | None:
    if not world:
        return None
    return {k: (list(world[k]) if isinstance(world[k], (list, tuple)) else world[k]) for k in WORLD_KNOBS if k in world}


def _drive(config) -> dict | None:
    if not config:
        return None
    return {k: list(config[k]) if isinstance(config[k], tuple) else config[k] for k in DRIVE_KNOBS if k in config}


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
    w = d.get("world")
    if w:
        items += [
            "- **The world's calibration** (knobs of `jaxtrail/world/config.py`, chosen so that the two robots "
            "fail on different pairs, as the papers' robots do; none is a label-dependent edit). Poses: the "
            f"papers' headings {', '.join(f'{v:g}' for v in w['yaw_offsets_deg'])} degrees with "
            f"{w['yaw_jitter_deg']:g} degrees of jitter, and no pose within {w['label_margin_deg']:g} degrees of a "
            "class boundary (the papers' three headings put few samples there; our assumption). Trails "
            f"{w['trail_width_range'][0]:g} to {w['trail_width_range'][1]:g} m wide; canopy shadow on "
            f"{pct(w['shadow_density'], 0)}% of the ground; each camera's own exposure gain "
            f"(log-normal, sigma {w['exposure_sigma']:g}); a bush in front of the ground robot on "
            f"{pct(w['bush_probability'], 0)}% of the pairs (radius {w['bush_radius_range'][0]:g} to "
            f"{w['bush_radius_range'][1]:g} m) and foliage by the drone's lens on {pct(w['leaf_probability'], 0)}% "
            f"(radius {w['leaf_radius_range'][0]:g} to {w['leaf_radius_range'][1]:g} m).",
            "- **Limited view.** The ground robot turns "
            f"{w['limited_view_yaw_deg'][0]:g} to {w['limited_view_yaw_deg'][1]:g} degrees from the trail and a pair "
            f"is kept only if its ground image shows at most {w['limited_view_max_trail_pixels']} trail pixels; "
            + ("the aerial robot keeps a basic move-left / move-right pose to the same side and gives the label, as "
               "SF-Cooper collected its set (the papers do not say how far the ground robot turned)."
               if w["limited_view_aerial"] == "basic" else
               "the aerial robot turns with it (`limited_view_aerial = \"turned\"`), which the papers did not do: "
               "their drone kept a basic pose and saw the trail."),
        ]
    dr = d.get("drive")
    if dr:
        items.append(
            "- **The closed loop's controller.** The papers' reactive controller turns "
            f"{dr['yaw_gain']:g} rad/s per unit of P(MR) - P(ML) and drives {dr['speed_gain']:g} m/s per unit of "
            f"P(GS) (the papers give no gains), at least {dr['min_speed']:g} m/s for an unsure command"
            + (f", a floor that falls by {dr['turn_slowdown']:g} of itself per unit of |P(MR) - P(ML)| so that a clear "
               "turn is made slowly (the papers' speed is P(GS) alone)" if dr.get("turn_slowdown") else "")
            + (f"; a decision ends after a metre or {dr['max_cycle_s']:g} s under its own command, whichever comes "
               "first" if dr.get("max_cycle_s") else "")
            + ". Every decision steers by class "
            "probabilities: a decision taken alone by the classifier's, a fused one by the head's (SOFTMAX's and "
            "the DNN's own; for the SVM, which gives decision values, the softmax of its values times one slope "
            "fitted on the fusion split's out-of-fold values, which keeps the SVM's decisions). The robot "
            "travels blind under its previous command for the whole of a decision's latency, then a metre under "
            "the new one, so at long latencies a decision covers more than the papers' metre. A "
            f"departure (an intervention) is a lateral offset beyond half the {dr['width_m']:g} m trail plus "
            f"{dr['margin_m']:g} m, or a heading error beyond {dr['max_heading_error_deg']:g} degrees"
            + (f" held for {dr['heading_hold_s']:g} s, so a robot turned as far as a limited-view pose has that long "
               "to turn back (the papers give no rule)."
               if dr.get("heading_hold_s") else ", so a robot turned as far as a limited-view pose is reset at once.")
            + (f" Disturbances the papers did not stage ({dr['disturbance_rate']:g} per 100 m of course, each "
               f"turning the ground robot {dr['disturbance_deg'][0]:g} to {dr['disturbance_deg'][1]:g} degrees "
               "from the trail) put it in that pose." if dr.get("disturbance_rate") else ""))
    return "\n".join(["## Deviations from the papers", "", *items])
