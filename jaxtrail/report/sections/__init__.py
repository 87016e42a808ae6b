"""The report's sections, one module each: ``compute(...) -> dict`` (that section's part of
``results.json``) and ``render(results) -> str`` (its markdown).

Each needs only :mod:`jaxtrail.report.context` and :mod:`jaxtrail.report.format`;
:mod:`jaxtrail.report.build` calls them in order.
"""
