"""The papers' own reference numbers, as data (docs/METHOD.md, results the papers report).

These are the numbers DL-Cooper (IJCNN 2018) and SF-Cooper (Sensors 2019, 19(4), 823)
print, measured on their real data and simulator. jaxtrail never reproduces them
exactly (its data is the synthetic world); the report shows them in adjacent columns,
labelled as the papers' numbers. Nothing here is a result of a jaxtrail run.

Accuracies are kept exactly as printed, in percent (``*_PCT``);
:func:`reference` returns everything as one JSON-ready dict with accuracies as
fractions in [0, 1], the unit the report uses for its own measurements.

Confusion matrices use the papers' column order (``PAPER_CLASS_ORDER``: ML, MR, GS),
rows are true labels; limited-view tables have no GS row (docs/METHOD.md, labels: a
limited-view label is never GS).
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = [
    "ALEXNET",
    "CONFUSION",
    "DNN_HPARAMS",
    "DL_COOPER_ACCURACY_PCT",
    "DL_COOPER_THRESHOLD",
    "FIG5_FIG6_END_POINTS_PCT",
    "FIG7",
    "PAPER_CLASS_ORDER",
    "SOLVER",
    "SVM_HPARAMS",
    "SF_COOPER_RECOMMENDED_THRESHOLDS",
    "TABLE3_PCT",
    "TEST_SET",
    "TRAINING_TIME",
    "THEOREM1_EXAMPLE",
    "THEOREM2_EXAMPLE",
    "reference",
]

# Column (and row) order of SF-Cooper Tables 4 to 7.
PAPER_CLASS_ORDER = ("ML", "MR", "GS")

# SF-Cooper Table 3: basic test set, threshold 1, mean and std over 5 runs, percent.
# Keys are jaxtrail's combo names ("<head>_<input>") plus the two single robots.
TABLE3_PCT = {
    "ground": (77.5, 0.93),
    "aerial": (78.4, 1.46),
    "svm_decision": (92.6, 0.48),
    "softmax_decision": (91.2, 0.73),
    "dnn_decision": (90.4, 1.33),
    "svm_feature": (89.5, 0.67),
    "softmax_feature": (88.7, 0.98),
    "dnn_feature": (95.2, 1.05),
}
TABLE3_RUNS = 5

# SF-Cooper Tables 4 to 7: counts, rows = true label, columns = PAPER_CLASS_ORDER.
CONFUSION = {
    ("svm_decision", "basic"): {
        "table": 4,
        "rows": {"ML": (1114, 21, 63), "MR": (10, 1086, 92), "GS": (45, 38, 1139)},
    },
    ("svm_decision", "limited_view"): {
        "table": 5,
        "rows": {"ML": (555, 37, 8), "MR": (20, 569, 11)},
    },
    ("dnn_feature", "basic"): {
        "table": 6,
        "rows": {"ML": (1179, 13, 6), "MR": (22, 1113, 53), "GS": (43, 36, 1143)},
    },
    ("dnn_feature", "limited_view"): {
        "table": 7,
        "rows": {"ML": (457, 58, 85), "MR": (78, 471, 51)},
    },
}

# SF-Cooper Figs. 5 and 6: accuracy with 0 and with all 15 limited-view test locations
# added, percent, for the methods whose end points the text and tables give.
FIG5_FIG6_LOCATIONS = 15
FIG5_FIG6_END_POINTS_PCT = {
    "ground": (79.2, 65.3),
    "svm_decision": (92.6, 92.8),
    "dnn_feature": (95.2, 90.7),
}

# SF-Cooper Fig. 7: SVM accuracy over thresholds 0.70..1.0 x limited-view locations,
# flat from 0.70 to 0.85, a sharp rise from 0.85 to 0.90.
FIG7 = {
    "threshold_range": (0.70, 1.0),
    "flat_range": (0.70, 0.85),
    "rise_range": (0.85, 0.90),
}
SF_COOPER_RECOMMENDED_THRESHOLDS = (0.90, 1.0)

# DL-Cooper eq. 7 picked this threshold.
DL_COOPER_THRESHOLD = 0.75

# DL-Cooper: ground alone -> SVM / SOFTMAX decision fusion, percent.
DL_COOPER_ACCURACY_PCT = {
    "simulation": {"ground": 77.5, "svm": 92.6, "softmax": 91.2},
    "real_world": {"ground": 80.3, "svm": 95.3, "softmax": 94.1},
}

# SF-Cooper section 5.3.1, Theorem 1 example: G = 0.775, F = 0.952 gives "H >= G iff p <= 0.852".
THEOREM1_EXAMPLE = {"G": 0.775, "F": 0.952, "max_false_positive_rate": 0.852}

# SF-Cooper section 5.3.2: l_g about 0.18, l_f about 1.92 (no unit given; seconds is our reading).
THEOREM2_EXAMPLE = {"ground_latency_s": 0.18, "fusion_latency_s": 1.92}

# DL-Cooper section V.C: the SVM's grid-search values (RBF kernel).
SVM_HPARAMS = {"C": 5e3, "gamma": 0.005}

# The classifiers' solver (SF-Cooper section 5.2): SGD, learning rate 0.005 x 0.95 per epoch,
# momentum 0.9, weight decay 5e-4, 90 epochs.
SOLVER = {"learning_rate": 0.005, "lr_decay": 0.95, "momentum": 0.9, "weight_decay": 5e-4, "epochs": 90}

# SF-Cooper section 5.2: the four-layer DNN's hyperparameters (its eq. 2, section 4.2, sums the loss).
DNN_HPARAMS = {"learning_rate": 0.7, "lambda": 3e-5, "max_epochs": 300, "tol": 1e-5}

# The papers' classifier: AlexNet on images rescaled to 224 x 224 (SF-Cooper section 5.2), FC7 features.
ALEXNET = {"input_size": 224, "feature_dim": 4096, "decision_dim": 3}

# The classifiers' quoted training time: 90 epochs in 60 h on one Tesla K80 (SF-Cooper; DL-Cooper: 46 h).
TRAINING_TIME = {"hours": 60.0, "gpu": "Tesla K80", "epochs": 90, "source": "SF-Cooper; DL-Cooper quotes 46 h"}

# SF-Cooper test set: basic pairs per class and limited-view pairs per class.
TEST_SET = {
    "basic": {"ML": 1198, "MR": 1188, "GS": 1222},
    "limited_view": {"ML": 600, "MR": 600},
    "limited_view_locations": 15,
}


def _fraction(percent: float) -> float:
    # Rounded so that 92.6 -> 0.926 exactly as printed, not 0.9259999999.
    return round(percent / 100.0, 6)


def reference() -> dict[str, Any]:
    """The papers' numbers as one JSON-ready dict, accuracies as fractions.

    Returns:
      ``{"source", "table3", "confusion", "limited_view_end_points", "fig7",
      "threshold", "dl_cooper", "theorem1_example", "theorem2_example", "test_set"}``.
      ``table3[name] = {"mean", "std", "runs"}``; ``confusion`` is a list of
      ``{"combo", "subset", "table", "order", "rows": {true: [counts]}, "row_totals"}``;
      ``limited_view_end_points[name] = {"start", "end", "locations"}``.
    """
    confusion = []
    for (combo, subset), entry in CONFUSION.items():
        rows = {true: list(counts) for true, counts in entry["rows"].items()}
        confusion.append({
            "combo": combo,
            "subset": subset,
            "table": entry["table"],
            "order": list(PAPER_CLASS_ORDER),
            "rows": rows,
            "row_totals": {true: int(sum(counts)) for true, counts in rows.items()},
        })
    return {
        "source": "the papers' published numbers (docs/METHOD.md, results the papers report), not a jaxtrail measurement",
        "table3": {
            name: {"mean": _fraction(mean), "std": _fraction(std), "runs": TABLE3_RUNS}
            for name, (mean, std) in TABLE3_PCT.items()
        },
        "confusion": confusion,
        "limited_view_end_points": {
            name: {"start": _fraction(start), "end": _fraction(end), "locations": FIG5_FIG6_LOCATIONS}
            for name, (start, end) in FIG5_FIG6_END_POINTS_PCT.items()
        },
        "fig7": {key: list(value) for key, value in FIG7.items()},
        "threshold": {
            "dl_cooper_eq7": DL_COOPER_THRESHOLD,
            "sf_cooper_recommended": list(SF_COOPER_RECOMMENDED_THRESHOLDS),
        },
        "dl_cooper": {
            setting: {name: _fraction(value) for name, value in values.items()}
            for setting, values in DL_COOPER_ACCURACY_PCT.items()
        },
        "theorem1_example": dict(THEOREM1_EXAMPLE),
        "theorem2_example": dict(THEOREM2_EXAMPLE),
        "test_set": copy.deepcopy(TEST_SET),
    }
