"""The report's small pure helpers: JSON-ready numbers and the markdown formatting.

Needs only NumPy. Formatting only: every number a section prints is a field of
``results`` (times 100 for percent, times 1000 for milliseconds).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np


HEAD_LABELS = {"svm": "SVM", "softmax": "SOFTMAX", "dnn": "4-layer DNN"}
SINGLE_LABELS = {"ground": "ground robot alone", "aerial": "aerial robot alone"}


def num(x) -> float | None:
    """A JSON-ready float (7 decimals), None for NaN / inf / None."""
    if x is None:
        return None
    x = float(x)
    return round(x, 7) if np.isfinite(x) else None


def nums(x) -> list:
    arr = np.asarray(x, np.float64)
    out = np.round(arr, 7).astype(object)
    out[~np.isfinite(arr)] = None
    return out.tolist()


def combo_label(combo: Mapping[str, Any]) -> str:
    return f"{HEAD_LABELS.get(combo['head'], combo['head'])} {combo['input']} fusion"


def pct(x, digits: int = 1, sign: bool = False) -> str:
    if x is None:
        return "n/a"
    return f"{100 * x:+.{digits}f}" if sign else f"{100 * x:.{digits}f}"


def frac(x, digits: int = 3, sign: bool = False) -> str:
    if x is None:
        return "n/a"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def ms(x) -> str:
    return "n/a" if x is None else f"{1000 * x:.2f} ms"


def pairs(count: int) -> str:
    return f"{count} pair" if count == 1 else f"{count} pairs"


def pm(mean, std) -> str:
    return f"{pct(mean)} ± {pct(std, 2)}" if std is not None else f"{pct(mean)} (one run)"


def which_fit(seed: int, seeds: int, deterministic: bool = False) -> str:
    """Which fit of a head a section shows: ``seed 2, counting from 0, of 5``, or ``one fit,
    deterministic`` for a head whose fit ignores the seed, ``one seed`` for a run of one."""
    if deterministic:
        return "one fit, deterministic"
    return "one seed" if seeds == 1 else f"seed {seed}, counting from 0, of {seeds}"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def compare(x, word_more: str, word_less: str, word_same: str = "the same as") -> str:
    if x is None:
        return "not comparable to"
    return word_more if x > 0 else word_less if x < 0 else word_same


def figure(results, key: str) -> str:
    for fig in results.get("figures", []):
        if fig["key"] == key:
            return f"\n![{fig['title']}]({fig['file']})\n\n*{fig['title']}.* {fig['caption']}\n"
    return ""
