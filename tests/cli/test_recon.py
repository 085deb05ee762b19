"""``chord reconstruct`` on several photos: the images of folders, one result folder each, a failing photo
named while the others go on, and the batch's report.html drawn in headless chromium.

The reconstructions need mediapipe and the landmarker bundle (``chord setup landmarker``) and skip without
them; the photos are the shipped bottle example (MediaPipe finds its hand).
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import ExifTags, Image

from chord.cli import main
from chord.cli.recon import photo_paths, result_names
from chord.cli.registry import CLIError
from chord.demo import SHIPPED_EXAMPLES
from chord.recon.landmarks import default_bundle

needs_landmarker = pytest.mark.skipif(
    not default_bundle().is_file(), reason="needs the hand landmarker: chord setup landmarker (and mediapipe)")


def test_folders_give_their_image_files_sorted_and_colliding_names_are_made_unique(tmp_path):
    folder = tmp_path / "photos"
    folder.mkdir()
    for name in ("b.JPG", "a.png", "notes.txt", ".hidden.jpg", "c.webp"):
        (folder / name).write_bytes(b"x")
    (folder / "sub.png").mkdir()
    other = tmp_path / "a.jpeg"
    other.write_bytes(b"x")
    paths = photo_paths([folder, other])
    assert [p.name for p in paths] == ["a.png", "b.JPG", "c.webp", "a.jpeg"]
    assert result_names(paths, taken=("report.html",)) == ["a", "b", "c", "a-2"]
    assert result_names([Path("x/report.html.png"), Path("y/report.html.jpg")], taken=("report.html",)) == [
        "report.html-2", "report.html-3"]
    with pytest.raises(CLIError, match="a folder without image files"):
        photo_paths([tmp_path / "photos" / "sub.png"])
    with pytest.raises(CLIError, match="no such file or folder"):
        photo_paths([tmp_path / "none.jpg"])


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """``chord reconstruct FOLDER``: the bottle as a PNG and as a JPEG with a 35 mm-equivalent focal length in its
    EXIF, an unreadable .jpg and a text file. Returns (exit status, stdout, stderr, --out)."""
    if not default_bundle().is_file():
        pytest.skip("needs the hand landmarker: chord setup landmarker (and mediapipe)")
    root = tmp_path_factory.mktemp("batch")
    folder = root / "photos"
    folder.mkdir()
    rgb = np.load(SHIPPED_EXAMPLES / "samples" / "bottle-00000-g00-v00.npz")["rgb"]
    Image.fromarray(rgb).save(folder / "a.png")
    exif = Image.Exif()
    exif.get_ifd(ExifTags.IFD.Exif)[41989] = 26
    Image.fromarray(rgb).save(folder / "b.jpg", exif=exif, quality=95)
    (folder / "broken.jpg").write_bytes(b"not a JPEG")
    (folder / "notes.txt").write_text("not an image, not read")
    out, stdout, stderr = root / "out", io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main(["reconstruct", str(folder), "--category", "bottle", "--no-progress", "--out", str(out)])
    return status, stdout.getvalue(), stderr.getvalue(), out


@needs_landmarker
def test_a_folder_with_an_unreadable_file_reconstructs_the_others_and_names_it(batch):
    status, stdout, stderr, out = batch
    assert status == 1
    assert stderr.strip().splitlines()[-1].endswith("chord: 1 of 3 photos failed: " + str(out.parent / "photos" /
                                                                                       "broken.jpg"))
    lines = stdout.strip().splitlines()
    assert len(lines) == 4 and lines[-1].startswith("reconstructed 2 of 3 photos into ")
    assert lines[2].endswith("broken.jpg: failed: not a readable image (UnidentifiedImageError)")
    assert "a bottle (" in lines[0] and lines[0].endswith(f"-> {out / 'a'}")
    assert sorted(p.name for p in out.iterdir()) == [".chord-output", "a", "b", "plotly.min.js", "report.html"]
    files = {"object.ply", "object.obj", "hand.ply", "hand.obj", "overlay.png", "two_views.png", "input.png",
             "camera.json", "weights.json"}
    assert {p.name for p in (out / "a").iterdir()} == files == {p.name for p in (out / "b").iterdir()}
    cameras = {n: json.loads((out / n / "camera.json").read_text()) for n in ("a", "b")}
    assert cameras["a"]["source"] == "default 0.9 x longer side" and cameras["a"]["K"][0][0] == pytest.approx(230.4)
    f = 26 / 43.2666 * np.hypot(256, 256)
    assert cameras["b"]["source"] == "EXIF 35 mm equivalent" and cameras["b"]["K"][0][0] == pytest.approx(f, rel=1e-4)
    assert "camera fx=" in lines[1] and "(EXIF 35 mm equivalent)" in lines[1]


@needs_landmarker
@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_the_batch_report_draws_in_headless_chromium_without_console_errors(batch, tmp_path):
    from tests.browser import load_page

    out = batch[3]
    page = (out / "report.html").read_text()
    assert re.findall(r'src="([^"]+)"', page) == ["plotly.min.js", "a/input.png", "a/overlay.png", "b/input.png",
                                                  "b/overlay.png"]
    assert "broken.jpg failed: not a readable image" in page and "<table>" not in page  # photos: no metrics
    scenes = json.loads(re.search(r"const scenes = (\{.*?\});\n", page).group(1))
    assert [[t["name"] for t in s] for s in scenes.values()] == [["reconstruction", "hand"]] * 2
    shot, errors = load_page(out / "report.html", tmp_path / "report.png", size=(1200, 900))
    assert errors == []
    blue = (shot[..., 2] > 150) & (shot[..., 0] < 140) & (shot[..., 1] > 100) & (shot[..., 1] < 200)
    # the 3D views (420 px wide, at the right; the overlays' blue is left of them) draw the reconstructions through
    # WebGL: 6,600 blue pixels measured
    assert blue[:, 1200 - 24 - 420:].sum() > 3000
