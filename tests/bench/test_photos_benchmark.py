"""``benchmarks/photos.py``: the polygon masks against closed forms, the gallery's manifest, the skipping of
photos that are not there, and the overall figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from chord.io.checksum import sha256_file
from tests.bench import BENCHMARKS, load_benchmark

SCRIPT = BENCHMARKS / "photos.py"


@pytest.fixture(scope="module")
def mod():
    return load_benchmark("photos")


def square(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def test_a_square_covers_its_area_and_offset_squares_have_the_closed_form_iou(mod):
    m = mod.polygon_mask([square(2, 3, 7, 9)], 10, 12)
    assert m.sum() == 5 * 6
    assert m[3:9, 2:7].all() and m.sum() == m[3:9, 2:7].sum()  # exactly those pixels
    assert mod.polygon_mask([square(2, 3, 7, 9)[::-1]], 10, 12).sum() == 30  # either winding
    a = mod.polygon_mask([square(0, 0, 4, 4)], 8, 8)
    b = mod.polygon_mask([square(2, 0, 6, 4)], 8, 8)
    assert mod.mask_iou(a, b) == pytest.approx(8 / 24)
    assert mod.mask_iou(a, a) == 1.0 and mod.mask_iou(a, ~a) == 0.0


def test_a_triangle_covers_about_its_area_and_holes_and_scaling_follow(mod):
    tri = np.array([[0.0, 0.0], [200.0, 0.0], [0.0, 100.0]])
    assert abs(int(mod.polygon_mask([tri], 200, 100).sum()) - 10000) <= 100  # half of 200 x 100, up to the edge
    ring = mod.PolygonMask("x", (20, 20), [square(0, 0, 10, 10)], [square(2, 2, 6, 6)])
    assert ring.raster().sum() == 100 - 16
    assert ring.raster(40, 40).sum() == 4 * (100 - 16)  # a copy twice the size: the polygons scale with it


def test_the_silhouette_of_a_mesh_is_its_projected_faces(mod):
    v = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
    mesh = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    sil = mod.silhouette(mesh, K, 80, 100)
    assert mod.mask_iou(sil, mod.polygon_mask([square(40, 30, 60, 50)], 100, 80)) == 1.0
    assert not mod.silhouette(None, K, 80, 100).any()


def test_read_mask_refuses_points_outside_the_image(mod, tmp_path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"image": "a.png", "size": [10, 10], "polygons": [[[0, 0], [11, 0], [5, 5]]]}))
    with pytest.raises(ValueError, match="outside the 10x10 image"):
        mod.read_mask(p)
    p.write_text(json.dumps({"image": "a.png", "size": [10, 10], "polygons": [[[0, 0], [5, 5]]]}))
    with pytest.raises(ValueError, match="at least 3"):
        mod.read_mask(p)


def test_the_gallery_manifest_is_valid(mod):
    from chord.objects.categories import category_names

    photos = mod.read_manifest(mod.GALLERY)
    assert len(photos) >= 8 and len({p.category for p in photos}) >= 4
    assert {p.category for p in photos} <= set(category_names())
    listed = {p.file for p in photos if p.shipped} | {p.mask for p in photos} | {"manifest.json", "NOTICE.md"}
    assert {f.name for f in mod.GALLERY.iterdir()} == listed  # nothing unlisted, nothing missing
    for p in photos:
        mask = mod.read_mask(mod.GALLERY / p.mask)  # inside its image (read_mask checks)
        assert mask.image == p.file and mask.raster().any()
        if p.shipped:
            path = mod.GALLERY / p.file
            assert sha256_file(path) == (p.shipped_sha256 or p.sha256), p.file
            w, h = Image.open(path).size
            if p.downscaled:
                assert max(w, h) <= 1024 and abs(w / h - mask.size[0] / mask.size[1]) < 0.01
            else:
                assert (w, h) == mask.size and not p.shipped_sha256
        else:
            assert p.why_not_shipped and not (mod.GALLERY / p.file).exists()


def test_only_permissively_licensed_photos_are_shipped_and_the_notice_names_exactly_them(mod):
    photos = mod.read_manifest(mod.GALLERY)
    shipped = {p.file for p in photos if p.shipped}
    assert shipped  # the figure's pixel-free tiles are not all it draws
    for p in photos:
        if p.shipped:  # a permissive repository, and no dataset terms on the frame itself (FreiHAND, HO-3D)
            assert p.source["licence"] in {"MIT", "Apache-2.0"} and "research" not in p.note.lower(), p.file
        if "freihand" in p.note.lower():
            assert not p.shipped and "research-only" in p.why_not_shipped, p.file
    notice = (mod.GALLERY / "NOTICE.md").read_text()
    noticed = {line.split("`")[1] for line in notice.splitlines() if line.startswith("- `")}
    assert noticed == shipped


def _gallery(tmp_path: Path, sha: str) -> Path:
    gallery = tmp_path / "gallery"
    gallery.mkdir(parents=True)
    entry = {"file": "held.png", "category": "mug", "object": "a mug", "shipped": False, "sha256": sha,
             "mask": "held.mask.json", "why_not_shipped": "no licence",
             "source": {"repository": "someone/repo", "commit": "abc123", "path": "img/held.png",
                        "licence": "no licence"}}
    (gallery / "manifest.json").write_text(json.dumps({"photos": [entry]}))
    (gallery / "held.mask.json").write_text(json.dumps({"image": "held.png", "size": [8, 8],
                                                        "polygons": [square(1, 1, 5, 5).tolist()]}))
    return gallery


def test_an_absent_unshipped_photo_is_skipped_with_where_it_comes_from(mod, tmp_path, capsys):
    gallery, photos = _gallery(tmp_path, "0" * 64), tmp_path / "photos"
    photos.mkdir()
    out = tmp_path / "r.json"
    assert mod.main(["--gallery", str(gallery), "--photos", str(photos), "--json", str(out)]) == 1  # none ran
    err = capsys.readouterr().err
    assert "held.png: skipped, not in" in err and "someone/repo@abc123:img/held.png" in err
    report = json.loads(out.read_text())
    assert report["photos"][0]["status"] == "skipped" and report["overall"]["skipped"] == ["held.png"]


def test_a_photo_whose_bytes_differ_is_skipped(mod, tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    Image.new("RGB", (8, 8)).save(photos / "held.png")
    photo = mod.read_manifest(_gallery(tmp_path, "0" * 64))[0]
    path, why = mod.locate(photo, tmp_path / "gallery", photos)
    assert path is None and f"has sha256 {sha256_file(photos / 'held.png')}, not the manifest's" in why
    photo = mod.read_manifest(_gallery(tmp_path / "b", sha256_file(photos / "held.png")))[0]
    assert mod.locate(photo, tmp_path / "b" / "gallery", photos) == (photos / "held.png", "")


def test_the_overall_figures_count_failures_as_zero(mod):
    R = mod.PhotoResult
    results = [R("a", "mug", True, "reconstructed", True, iou=0.6, seconds=3.0),
               R("b", "mug", False, "no hand", False, iou=0.0, seconds=0.05),
               R("c", "box", False, "reconstructed", True, iou=0.3, seconds=5.0),
               R("d", "box", False, "skipped")]
    s = mod.summary(results)
    assert (s["run"], s["skipped"], s["hand_found"]) == (3, ["d"], 2)
    assert s["hand_found_rate"] == pytest.approx(2 / 3) and s["mean_iou"] == pytest.approx(0.3)
    assert s["mean_iou_reconstructed"] == pytest.approx(0.45)
    assert (s["seconds_median"], s["seconds_max"]) == (4.0, 5.0)  # over the photos whose hand was found
    assert s["per_category"]["box"] == {"photos": 1, "hand_found": 1, "mean_iou": 0.3}
    assert s["targets"] == {"hand_found_rate": False, "mean_iou": False, "seconds_per_photo": True}


def test_the_recorded_command_hides_the_users_photo_folder(mod):
    assert mod.command_words(["--photos", "/home/me/p", "--only", "a.png"]) == ["--photos", "PHOTOS", "--only", "a.png"]
    assert mod.command_words(["--photos=/home/me/p"]) == ["--photos=PHOTOS"]


def _shown_and_result(mod, shipped: bool, found: bool):
    """A 60x80 photo of magenta noise with a square mask; found: a reconstruction whose object is a square of the
    photo and whose hand is a quad beside it, its 21 landmarks on a line."""
    from types import SimpleNamespace

    rng = np.random.default_rng(0)
    rgb = np.zeros((60, 80, 3), np.uint8)
    rgb[..., 0] = rgb[..., 2] = rng.integers(200, 256, (60, 80))
    mask = mod.PolygonMask("p.png", (80, 60), [square(20, 10, 50, 40)])
    K = np.array([[100.0, 0, 40], [0, 100.0, 30], [0, 0, 1]])
    R = mod.PhotoResult
    if not found:
        return (mod.Shown(rgb, mask, None, np.zeros((60, 80), bool)),
                R("p.png", "mug", shipped, "no hand", False, iou=0.0, seconds=0.05))
    quad = np.array([[0.0, -0.1, 1.0], [0.2, -0.1, 1.0], [0.2, 0.1, 1.0], [0.0, 0.1, 1.0]])  # x 40..60, y 20..40 px
    hand = trimesh.Trimesh(quad, [[0, 1, 2], [0, 2, 3]], process=False)
    sil = mod.polygon_mask([square(25, 15, 45, 35)], 80, 60)
    landmarks = SimpleNamespace(uv=np.stack([np.linspace(42, 58, 21), np.full(21, 30.0)], 1))
    rec = SimpleNamespace(mesh=None, hand_mesh=hand, K=K, landmarks=landmarks)
    return mod.Shown(rgb, mask, rec, sil), R("p.png", "mug", shipped, "reconstructed", True, iou=0.44, seconds=3.0)


def _magenta(tile: np.ndarray) -> int:
    """How many of a tile's pixels look like the test photo (red and blue high, green low)."""
    t = tile.astype(int)
    return int(((t[..., 0] > 150) & (t[..., 2] > 150) & (t[..., 1] < 100)).sum())


@pytest.mark.parametrize("found", [True, False])
def test_the_figure_draws_an_unshipped_photos_tiles_without_its_pixels(mod, found):
    shown, result = _shown_and_result(mod, shipped=False, found=found)
    tiles, captions = mod.tiles_of(shown, result, 128, pixels=False)
    assert [_magenta(t) for t in tiles] == [0, 0]
    grey = np.all(tiles[1] == mod.GREY, axis=-1).sum()
    assert grey > 0.2 * 128 * 128  # the canvas is the neutral grey
    green = np.all(np.abs(tiles[0].astype(int) - (0.4 * np.array(mod.GREY) + 0.6 * np.array(mod.MASK_RGB))) <= 2,
                   axis=-1)
    assert green.sum() > 0.1 * 128 * 128  # the mask filled
    yellow = np.all(tiles[0] == mod.KEYPOINT_RGB, axis=-1).sum()
    assert (yellow > 0) == found  # the landmarks, where a hand was found
    blue = (tiles[1][..., 2].astype(int) - tiles[1][..., 0] > 60).sum()
    assert (blue > 0.05 * 128 * 128) == found  # the object's silhouette
    assert captions[0] == "p.png (mug)" and "IoU" in captions[1]
    with_pixels, _ = mod.tiles_of(shown, result, 128, pixels=True)
    assert _magenta(with_pixels[0]) > 0.3 * 128 * 128  # the same photo drawn with its pixels


def test_the_figure_shows_the_pixels_of_shipped_photos_only_unless_asked(mod, tmp_path):
    items = [_shown_and_result(mod, shipped=True, found=False), _shown_and_result(mod, shipped=False, found=False)]
    shown, results = [s for s, _ in items], [r for _, r in items]
    for all_pixels, expected in ((False, [True, False]), (True, [True, True])):
        path = mod.write_figure(tmp_path / "f.png", shown, results, tile=64, per_row=1, all_pixels=all_pixels)
        sheet = np.asarray(Image.open(path).convert("RGB"))
        rows = np.array_split(sheet, 2, axis=0)  # one photo a row
        assert [_magenta(r) > 0.3 * 64 * 64 for r in rows] == expected
