"""`harness terrain ortho`: a GeoTIFF (and PNG + world file) whose georeferencing and pixels read back."""

import json
import subprocess
import sys

import numpy as np
import pytest

from harness.cli import main
from terrains.geotiff import read_geotiff
from terrains.ortho import ortho_image


def test_geotiff_ortho_reads_back(tmp_path, make):
    out = tmp_path / "boreal.tif"
    rc = main(["terrain", "ortho", "--terrain", "boreal", "--seed", "7", "--bbox", "-60.2,-40,140,80",
               "--gsd", "0.4", "--out", str(out), "--param", "lake_share=0.1", "--no-progress"])
    assert rc == 0
    img, georef, meta = read_geotiff(out)
    assert img.shape == (300, 501, 3) and img.dtype == np.uint8
    assert (georef.x_left_m, georef.y_top_m, georef.pixel_x_m) == (pytest.approx(-60.4), pytest.approx(80.0), 0.4)
    assert meta["terrain"]["kind"] == "boreal" and meta["terrain"]["params"]["lake_share"] == 0.1
    expected, _ = ortho_image(make("boreal", seed=7, texel_m=0.4, lake_share=0.1), (-60.2, -40, 140, 80), 0.4)
    assert np.array_equal(img, expected)
    import tifffile

    with tifffile.TiffFile(out) as tif:  # what a GIS needs: scale, tie point, GeoKeys
        tags = tif.pages[0].tags
        assert tags[33550].value[:2] == (0.4, 0.4)
        assert tags[33922].value[3:5] == (pytest.approx(-60.4), pytest.approx(80.0))
        assert tags[34735].value[0] == 1 and tif.pages[0].is_tiled


def test_png_ortho_with_world_file(tmp_path):
    out = tmp_path / "w.png"
    assert main(["terrain", "ortho", "--terrain", "water", "--bbox=-10,-10,10,10", "--gsd", "0.5",
                 "--out", str(out)]) == 0
    lines = (tmp_path / "w.pgw").read_text().split()
    assert [float(v) for v in lines] == [0.5, 0.0, 0.0, -0.5, -9.75, 9.75]  # pixel-centre convention
    side = json.loads((tmp_path / "w.json").read_text())
    assert side["width_px"] == 40 and side["terrain"]["kind"] == "water"


@pytest.mark.parametrize("argv, message", [
    (["--bbox", "0,0,-1,5"], "--bbox"),
    (["--gsd", "0"], "--gsd"),
    (["--param", "stand_density=3"], "--param stand_density"),
    (["--terrain", "tundra"], "unknown terrain kind"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, message):
    args = {"--terrain": "boreal", "--bbox": "0,0,10,10", "--gsd": "1", "--out": str(tmp_path / "x.tif")}
    args.update(dict(zip(argv[::2], argv[1::2])))
    assert main(["terrain", "ortho"] + [v for kv in args.items() for v in kv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "x.tif").exists()


def test_cli_process_exit_code(tmp_path):
    res = subprocess.run([sys.executable, "-m", "harness", "terrain", "ortho", "--terrain", "snow", "--bbox",
                          "-5,-5,5,5", "--gsd", "2", "--out", str(tmp_path / "nodir" / "x.tif")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--out" in res.stderr
