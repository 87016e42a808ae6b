"""``jaxtrail world preview``: a PNG mosaic of rendered pairs, the world section's knobs as flags."""

import cv2
import pytest

from jaxtrail import cli
from jaxtrail.cli import world as world_command


@pytest.mark.slow
def test_preview_writes_a_mosaic(tmp_path, capsys):
    out = tmp_path / "preview.png"
    assert cli.main(["world", "preview", "--out", str(out), "--n", "3", "--image-size", "16", "20",
                     "--world.trail-contrast", "0.5"]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert cv2.imread(str(out)).shape[1] == 3 * (160 + 4)  # three tiles in a row
    assert "3 pairs at 16x20" in capsys.readouterr().out


def test_the_world_flags_and_their_checks(capsys):
    args = world_command.parse(["preview", "--out", "p.png", "--world.beta-deg", "20", "--image-size", "8", "8"])
    assert args.world.beta_deg == 20.0 and args.world.image_size == (8, 8) and args.n == 16
    for flags, message in ((["--n", "0"], "--n: must be >= 1"),
                           (["--limited-view-fraction", "1.5"], "--limited-view-fraction: must be in [0, 1]")):
        with pytest.raises(SystemExit) as stop:
            cli.main(["world", "preview", "--out", "p.png", *flags])
        assert stop.value.code == 2
        assert message in " ".join(capsys.readouterr().err.split())
