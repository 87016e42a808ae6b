"""The stages of a reproduction, one module each: each reads its input stages' files and writes its own.

``data`` (the dataset), ``classifier`` (a robot's CNN: the ``train_ground`` and
``train_aerial`` stages), ``seeds`` (the classifiers' other seeds), ``extract`` (both robots'
probabilities and features), ``threshold`` (the run's eq. 7 threshold), ``fuse`` (the fusion
heads), ``latency`` (Theorem 2's timings), ``analyze`` (surface and theorems), ``drive`` (the
closed loop), ``report`` (REPORT.md, results.json, figures), and the tools on a finished run:
``sweep`` (a grid of one head) and ``robustness`` (world conditions). The files between them:
docs/CONTRACTS.md, read through :mod:`jaxtrail.contracts`.

Every stage module of a reproduction declares, for the pipeline's table
(:data:`jaxtrail.pipeline.STAGES`):

* ``INPUTS``: the stages whose folders it reads (``OPTIONAL_INPUTS``: those it reads where
  the run has them);
* ``SECTIONS``: the config sections its cache key hashes (``config_key(cfg, **options)``
  where the key needs a part of a section or more than whole sections);
* ``run(cfg, inputs, out, ctx, **options)``: reads ``inputs`` (stage name -> folder, only
  those it declares), writes ``out``; ``options`` are its row's in the table (the classifier
  stage's ``view``).

They are called by the command line (``jaxtrail.cli``) or the pipeline and never import either.
"""

from __future__ import annotations

from typing import Callable, NamedTuple


class Context(NamedTuple):
    """What the pipeline hands every stage beside its config and folders."""

    #: Progress messages.
    log: Callable[[str], None]
    #: Arrays shared between the stages of one reproduction (the ``train`` split, read once
    #: for the classifier stages).
    cache: dict


__all__ = ["Context"]
