"""PYTHONPATH=. python experiments/bench_latency.py [--model tiny|small|alexnet] [--frames 100] [--threshold 0.75 | --fuse-fraction 0.3] [--head softmax] [--ground-run DIR --aerial-run DIR] [--out DIR]

Measures the papers' latencies (docs/METHOD.md, Theorem 2; SF-Cooper Fig. 12) with
``jaxtrail.latency``: l_g (ground classifier alone, batch 1), l_extra (aerial
classifier + modelled Wi-Fi transfer + fusion head) and l_f (the always-fusing
run's mean) for decision and feature fusion, and a gated run of one decision per
frame pair, then compares the run's mean with the reuse decomposition
l_g + mu l_extra and with the papers' Theorem 2, l_g + mu l_f: every term a mean over the
same decisions, the gated and ungated runs timed end to end. Frames come from the synthetic world; the
classifiers are random-initialised unless trained runs are given (latency does not
depend on the weights, the fusion rate mu does: ``--fuse-fraction`` picks the
threshold as that quantile of the frames' confidences). The head is fitted on the
frames' own outputs and labels. Every number is printed next to a ratio measured in
the same run (the machine is shared: read the ratios).
"""

from __future__ import annotations

import argparse
import dataclasses
import os

import jax
import numpy as np

from jaxtrail import contracts, gate, latency, models, world
from jaxtrail.fusion import HEADS, INPUT_KEYS, make
from jaxtrail.stages import latency as latency_stage


def build_models(args):
    if args.ground_run or args.aerial_run:
        if not (args.ground_run and args.aerial_run):
            raise SystemExit("--ground-run and --aerial-run go together")
        return contracts.load_classifier(args.ground_run), contracts.load_classifier(args.aerial_run)
    size = args.image_size or (227 if args.model == "alexnet" else 48)
    model = models.create(args.model, image_size=(size, size))
    ground_key, aerial_key = jax.random.split(jax.random.key(args.seed))
    return (model, model.init(ground_key)), (model, model.init(aerial_key))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    parser.add_argument("--model", default="tiny", choices=models.MODEL_NAMES)
    parser.add_argument("--image-size", type=int, default=None,
                        help="model input side (default 48; 227 AlexNet)")
    parser.add_argument("--frame-size", type=int, default=None, help="rendered frame side (default: model's)")
    parser.add_argument("--frames", type=int, default=100, help="decisions in the run (one per metre)")
    parser.add_argument("--threshold", type=float, default=0.75, help="DL-Cooper's eq. 7 choice")
    parser.add_argument("--fuse-fraction", type=float, default=None)
    parser.add_argument("--head", default="softmax", choices=sorted(HEADS),
                        help="SF-Cooper Fig. 12 used SOFTMAX")
    parser.add_argument("--bandwidth-mbps", type=float, default=latency.DEFAULT_LINK.bandwidth_bps / 1e6)
    parser.add_argument("--rtt-ms", type=float, default=latency.DEFAULT_LINK.round_trip_s * 1e3)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--ground-run", default=None)
    parser.add_argument("--aerial-run", default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="folder for latency_<kind>.json and the Fig. 12 latency.json")
    args = parser.parse_args()

    (ground_model, ground_params), (aerial_model, aerial_params) = build_models(args)
    frame_side = args.frame_size or ground_model.image_size[0]
    config = dataclasses.replace(world.default_config(), image_size=(frame_side, frame_side))
    pairs = jax.device_get(world.sample_pairs(jax.random.key(args.seed + 1), args.frames, config))
    # Batched outputs of the frames: the head's training data and the confidence quantile.
    predict_ground, predict_aerial = (
        jax.jit(lambda p, x, m=m: m.apply(p, models.prepare_images(x, m.image_size))[1])
        for m in (ground_model, aerial_model))
    ground_aux = predict_ground(ground_params, pairs["ground"])
    aerial_aux = predict_aerial(aerial_params, pairs["aerial"])
    outputs = {"ground_probs": ground_aux["probs"], "aerial_probs": aerial_aux["probs"],
               "ground_features": ground_aux["features"], "aerial_features": aerial_aux["features"]}
    threshold = args.threshold
    if args.fuse_fraction is not None:
        threshold = float(np.quantile(np.asarray(gate.confidence(outputs["ground_probs"])), args.fuse_fraction))
    link = latency.WifiLink(bandwidth_bps=args.bandwidth_mbps * 1e6, round_trip_s=args.rtt_ms * 1e-3)
    head = make(args.head)
    print(f"{ground_model.name} {ground_model.image_size}, frames {frame_side}px, {args.frames} decisions, "
          f"head {args.head}, threshold {threshold:.4f}, link {args.bandwidth_mbps} Mbit/s + {args.rtt_ms} ms, "
          f"device {jax.devices()[0].platform}")

    reports = {}
    for kind in ("decision", "feature"):
        inputs = tuple(np.asarray(outputs[k]) for k in INPUT_KEYS[kind])
        head_params = head.fit(jax.random.key(args.seed + 2), inputs, np.asarray(pairs["label"]), None)
        report = latency_stage.measure_latency(
            ground_model, ground_params, aerial_model, aerial_params, head.predict, head_params,
            pairs["ground"], pairs["aerial"], input_kind=kind, threshold=threshold, link=link,
            n_warmup=args.warmup, n_repeats=args.repeats)
        reports[kind] = report
        ms = 1e3
        print(f"\n{kind} fusion ({report.payload_values} values, {report.payload_bytes} bytes on the link)")
        print(f"  l_g {report.l_g * ms:8.3f} ms   l_extra {report.l_extra * ms:8.3f} ms = aerial "
              f"{report.aerial_s * ms:.3f} + transfer (modelled) {report.transfer_s * ms:.3f} + head "
              f"{report.head_s * ms:.3f}")
        print(f"  always fusing (the papers' l_f, measured) {report.l_f * ms:8.3f} ms   l_g/l_f "
              f"{report.l_g / report.l_f:.3f}   mu {report.mu:.3f} (Theorem 2 bound {report.max_fusion_rate:.3f})")
        print(f"  gated mean {report.gated_mean * ms:8.3f} ms vs reuse l_g + mu l_extra "
              f"{report.reuse_gated * ms:8.3f} ms: ratio {report.gated_mean / report.reuse_gated:.3f}; vs the "
              f"papers' l_g + mu l_f {report.theorem2_gated * ms:8.3f} ms: ratio "
              f"{report.gated_mean / report.theorem2_gated:.3f}")
        assembled = float(report.curve(np.asarray([report.threshold]))["mean_latency"][0])
        print(f"  {report.statistic}s; runs timed {report.timing}: gated mean / the staged times assembled at "
              f"the same gate {report.gated_mean / assembled:.3f} (the rest is end-to-end overhead and noise)")
        medians = report.stage_medians
        print(f"  diagnostic, stage medians of {report.n_repeats} calls: l_g {medians['l_g'] * ms:.3f} ms, "
              f"l_extra {medians['l_extra'] * ms:.3f} ms (mean / median {report.l_g / medians['l_g']:.3f}, "
              f"{report.l_extra / medians['l_extra']:.3f})")
        print(f"  gated/ungated {report.gated_mean / report.ungated_mean:.3f}")
        if args.out:
            latency.save_report(report, os.path.join(args.out, f"latency_{kind}.json"))
    if args.out:
        latency.save_fig12(list(reports.values()), os.path.join(args.out, "latency.json"))
    decision, feature = reports["decision"], reports["feature"]
    print(f"\nfeature / decision: l_extra {feature.l_extra / decision.l_extra:.2f}x, ungated mean (l_f) "
          f"{feature.ungated_mean / decision.ungated_mean:.2f}x, "
          f"gated mean {feature.gated_mean / decision.gated_mean:.2f}x")


if __name__ == "__main__":
    main()
