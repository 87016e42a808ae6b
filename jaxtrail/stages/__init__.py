"""The pipeline's stages, above the kernels: each reads one stage's files and writes its own.

``fuse`` (:mod:`jaxtrail.stages.fuse`) and ``analyze`` (:mod:`jaxtrail.stages.analyze`);
the files they pass are described in docs/CONTRACTS.md. Stages import kernels
(``jaxtrail.fusion``, ``jaxtrail.surface``, ``jaxtrail.theory``, ...) and never the command
line (``jaxtrail.cli``) or the pipeline.
"""
