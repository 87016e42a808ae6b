"""Section ``confidence``: DL-Cooper Fig. 5b in kind, the ground robot's confidence for right and wrong decisions.

``compute`` needs the :class:`~jaxtrail.report.context.RunData` (the test split, and the fusion split
where the run has one); ``render`` the results' ``confidence`` and ``figures``.

DL-Cooper's eq. 7 reads two curves off these distributions: ``CL(t)``, the share of the ground
robot's correct decisions whose confidence ``psi`` is under ``t`` (sent to fusion), and
``WL(t)``, the same share of its wrong decisions. A gate helps where wrong decisions sit at
lower confidence than right ones: ``WL(t)`` rises ahead of ``CL(t)``.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from jaxtrail.report.context import RunData
from jaxtrail.report.format import figure, frac, num, nums, pct

#: Histogram bins of psi (a max over three classes lies in [1/3, 1]).
BINS = np.round(np.linspace(1.0 / 3.0, 1.0, 21), 6)


def _split(arrays: Mapping[str, np.ndarray], thresholds: np.ndarray) -> dict:
    label = np.asarray(arrays["label"])
    probs = np.asarray(arrays["ground_probs"], np.float32)
    psi = probs.max(axis=-1)
    right = np.argmax(probs, axis=-1) == label
    limited = np.asarray(arrays["limited_view"], bool)
    out = {"n": int(label.size), "n_right": int(right.sum()), "n_wrong": int((~right).sum())}
    below = (psi[None, :] < thresholds[:, None].astype(np.float32)) | (thresholds[:, None] >= 1.0)  # the gate
    out["CL"] = nums(below[:, right].mean(axis=1)) if right.any() else None
    out["WL"] = nums(below[:, ~right].mean(axis=1)) if (~right).any() else None
    for name, mask in (("right", right), ("wrong", ~right), ("limited", limited)):
        counts, _ = np.histogram(psi[mask], bins=BINS)
        out[f"hist_{name}"] = counts.astype(int).tolist()
        out[f"median_{name}"] = num(np.median(psi[mask])) if mask.any() else None
    # The share of right decisions a threshold at the median wrong confidence would fuse.
    out["cl_at_median_wrong"] = (num(np.mean(psi[right] < np.float32(out["median_wrong"])))
                                 if right.any() and out["median_wrong"] is not None else None)
    return out


def compute(run: RunData) -> dict:
    """psi of right and wrong ground decisions, and CL(t) / WL(t), on the fusion and test splits."""
    thresholds = np.asarray(run.inputs.surface["thresholds"], np.float64)
    splits = {}
    if run.inputs.fusion_split is not None:
        splits["fusion"] = _split(run.inputs.fusion_split, thresholds)
    splits["test"] = _split(run.inputs.predictions, thresholds)
    return {"thresholds": nums(thresholds), "bins": nums(BINS), "splits": splits,
            "eq7_split": "fusion" if "fusion" in splits else "test"}


def render(results) -> str:
    c = results["confidence"]
    s = c["splits"][c["eq7_split"]]
    test = c["splits"]["test"]
    text = [
        "## The ground robot's confidence, right and wrong (DL-Cooper Fig. 5b)",
        "",
        "Eq. 7 reads CL(t), the share of the ground robot's correct decisions with psi under t, and WL(t), the "
        f"share of its wrong ones, on the `{c['eq7_split']}` split ({s['n_right']} right, {s['n_wrong']} wrong "
        "decisions).",
        figure(results, "fig5b"),
        "**What this shows.** "
        f"The median confidence of a right ground decision is {frac(s['median_right'])} and of a wrong one "
        f"{frac(s['median_wrong'])} on the `{c['eq7_split']}` split; on the test split {frac(test['median_right'])} "
        f"and {frac(test['median_wrong'])}"
        + (f", and {frac(test['median_limited'])} on the limited-view pairs" if test["median_limited"] is not None
           else "")
        + ". "
        + ("Wrong decisions sit at lower confidence, so a threshold can send most of them to fusion while "
           "keeping most right ones." if (s["median_wrong"] or 0) < (s["median_right"] or 0) else
           "Wrong decisions are not less confident than right ones, so no threshold separates them.")
        + (f" A threshold at the median wrong confidence fuses half the wrong decisions and "
           f"{pct(s['cl_at_median_wrong'])}% of the right ones." if s["cl_at_median_wrong"] is not None else ""),
    ]
    return "\n".join(text)
