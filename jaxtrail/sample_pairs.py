"""The sample mosaic's categories and its pairs per category (the papers' Figs. 8 to 10 in kind).

Shared by the report, which picks the pairs (``jaxtrail.report.sections.samples``), and the
figures, which draw one row of that many pairs per category (``jaxtrail.figures``); it
imports nothing, so neither needs the other.
"""

# The mosaic's categories, (key, title), one row each (the papers' Figs. 8 to 10).
SAMPLE_CATEGORIES = (
    ("fusion_corrected", "fusion corrected the ground robot (basic view)"),
    ("fusion_corrected_limited_view", "fusion corrected the ground robot (limited view)"),
    ("both_right", "ground robot and fusion both right"),
    ("fusion_wrong", "fusion wrong"),
)
# Pairs per category in the sample mosaic (at most; fewer where a category has fewer).
SAMPLES_PER_CATEGORY = 4
