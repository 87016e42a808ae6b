"""The report stage notices an output it wrote that is gone or no longer its own."""

import hashlib
import json

from jaxtrail.stages import report as report_stage


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _written(tmp_path):
    out, stage = tmp_path / "run", tmp_path / "run" / "report-0123456789ab"
    (out / "figures").mkdir(parents=True)
    stage.mkdir()
    (out / "REPORT.md").write_text("# Report\n")
    (out / "results.json").write_text('{"table3": []}')
    (out / "figures" / "fig5.png").write_bytes(b"\x89PNG one")
    written = {"figures": ["figures/fig5.png"],
               "sha256": {n: _sha(out / n) for n in ("REPORT.md", "results.json")},
               "figures_sha256": {"fig5.png": _sha(out / "figures" / "fig5.png")}}
    (stage / report_stage.WRITTEN).write_text(json.dumps(written))
    return out, stage


def test_an_emptied_report_a_broken_results_file_or_a_changed_figure_is_not_cached(tmp_path):
    out, stage = _written(tmp_path)
    assert not report_stage.outputs_missing(stage, out)
    for path, content in ((out / "REPORT.md", b""), (out / "results.json", b"{"),
                          (out / "figures" / "fig5.png", b"\x89PNG another command's")):
        kept = path.read_bytes()
        path.write_bytes(content)
        assert report_stage.outputs_missing(stage, out), path
        path.write_bytes(kept)
        assert not report_stage.outputs_missing(stage, out)
    (out / "figures" / "fig5.png").unlink()
    assert report_stage.outputs_missing(stage, out)
