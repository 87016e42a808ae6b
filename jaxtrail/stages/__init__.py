"""The stages of a reproduction, one module each: each reads one stage's files and writes its own.

``classifier`` (a robot's CNN), ``extract`` (both robots' probabilities and features),
``fuse`` (the fusion heads, the run's eq. 7 threshold), ``latency`` (Theorem 2's timings),
``analyze`` (surface and theorems), ``report`` (REPORT.md, results.json, figures), and the
tools on a finished run: ``sweep`` (a grid of one head) and ``robustness`` (world
conditions). The files between them: docs/CONTRACTS.md. Called by the command line
(``jaxtrail.cli``) or the pipeline; they never import either.
"""
