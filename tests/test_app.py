"""``chord app``: the local web app served on 127.0.0.1, called over its API and drawn in headless chromium.

One server with the shipped weights serves the whole module. The reconstruction test needs the hand
landmarker (``chord setup landmarker``) and skips without it; the module skips without gradio
(``pip install -e '.[app]'``).
"""

from __future__ import annotations

import os
import shutil
import socket
import sys

import numpy as np
import pytest
import trimesh
from PIL import Image

os.environ["GRADIO_ANALYTICS_ENABLED"] = "False"  # before gradio is imported
pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")

from chord.app import NO_HAND, NO_IMAGE, shrink, write_glb  # noqa: E402
from chord.cli import main  # noqa: E402
from chord.demo import SHIPPED_EXAMPLES  # noqa: E402
from chord.recon.camera import parse_intrinsics  # noqa: E402
from chord.recon.landmarks import default_bundle  # noqa: E402

# gradio 6.33's queue statistics on pandas 3 (gradio's own code, every request)
pytestmark = pytest.mark.filterwarnings("ignore::pandas.errors.Pandas4Warning")
needs_landmarker = pytest.mark.skipif(
    not default_bundle().is_file(), reason="needs the hand landmarker: chord setup landmarker (and mediapipe)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server():
    """``chord app`` with the shipped weights, served by its own process on a free port: (URL, API client).

    A separate process, as users start it (and so native code of one test module cannot take the whole
    test process down with it)."""
    import subprocess
    import time
    import urllib.request

    if not default_bundle().is_file():
        pytest.skip("chord app needs the hand landmarker: chord setup landmarker")
    port = _free_port()
    url = f"http://127.0.0.1:{port}/"
    proc = subprocess.Popen([sys.executable, "-m", "chord.cli", "app", "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "GRADIO_ANALYTICS_ENABLED": "False"})
    try:
        deadline = time.time() + 180
        while True:
            if proc.poll() is not None:
                pytest.fail(f"chord app exited with status {proc.returncode}: {proc.stdout.read()[-2000:]}")
            try:
                with urllib.request.urlopen(url, timeout=5) as page:
                    if page.status == 200:
                        break
            except OSError:
                pass
            if time.time() > deadline:
                pytest.fail("chord app did not answer within 180 s")
            time.sleep(0.5)
        yield url, gradio_client.Client(url, verbose=False)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.fixture(scope="module")
def bottle(tmp_path_factory):
    """The shipped bottle example as a PNG and its intrinsics as the app's text."""
    d = np.load(SHIPPED_EXAMPLES / "samples" / "bottle-00000-g00-v00.npz")
    path = tmp_path_factory.mktemp("photos") / "bottle.png"
    Image.fromarray(d["rgb"]).save(path)
    K = d["K"]
    return path, f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"


def _call(client, image, category: str = "bottle", intrinsics: str = ""):
    return client.predict(gradio_client.handle_file(str(image)) if image is not None else None, category, intrinsics,
                          api_name="/reconstruct")


def test_the_api_has_one_named_endpoint(server):
    api = server[1].view_api(print_info=False, return_format="dict")
    assert list(api["named_endpoints"]) == ["/reconstruct"]
    assert [p["component"] for p in api["named_endpoints"]["/reconstruct"]["parameters"]] == [
        "Image", "Dropdown", "Textbox"]


@needs_landmarker
def test_a_photo_gives_the_overlay_the_3d_view_the_meshes_and_the_status(server, bottle):
    image, K = bottle
    overlay, view, files, status = _call(server[1], image, "bottle", K)
    assert Image.open(overlay).size == Image.open(image).size
    obj = trimesh.load(next(f for f in files if f.endswith("object.ply")), process=False)
    assert len(obj.faces) > 100 and 0.15 < obj.vertices[:, 2].mean() < 1.0  # camera frame, metres
    assert sorted(os.path.basename(f) for f in files) == ["hand.obj", "hand.ply", "object.obj", "object.ply"]
    scene = trimesh.load(view)  # the 3D view: the object and the hand, in glTF's axes (y up, z to the viewer)
    assert isinstance(scene, trimesh.Scene) and len(scene.geometry) == 2
    assert scene.bounds[:, 2].mean() == pytest.approx(-obj.vertices[:, 2].mean(), abs=0.1)
    assert status.startswith("Reconstructed a bottle: ") and "right hand" in status
    assert "object pose: grasp pose" in status and f"{len(obj.vertices):,} vertices" in status
    assert status.endswith("; camera: intrinsics box.")


@needs_landmarker
def test_without_intrinsics_the_camera_comes_from_the_uploads_exif(server, bottle, tmp_path):
    from PIL import ExifTags

    exif = Image.Exif()
    exif.get_ifd(ExifTags.IFD.Exif)[41989] = 26  # a 26 mm-equivalent lens
    Image.open(bottle[0]).save(tmp_path / "exif.jpg", exif=exif, quality=95)
    Image.open(bottle[0]).save(tmp_path / "plain.jpg", quality=95)
    assert _call(server[1], tmp_path / "exif.jpg")[3].endswith("; camera: EXIF 35 mm equivalent.")
    assert _call(server[1], tmp_path / "plain.jpg")[3].endswith("; camera: default 0.9 x longer side.")


@needs_landmarker
def test_a_photo_without_a_hand_is_a_message_not_a_crash(server, tmp_path):
    Image.new("RGB", (320, 240), (200, 180, 160)).save(tmp_path / "wall.png")
    assert _call(server[1], tmp_path / "wall.png") == (None, None, None, NO_HAND)
    assert NO_HAND.startswith("No hand found in the photo")


def test_no_image_an_unreadable_file_and_bad_intrinsics_are_messages(server, bottle, tmp_path):
    client = server[1]
    assert _call(client, None) == (None, None, None, NO_IMAGE)
    (tmp_path / "notes.png").write_text("not an image")
    *outputs, status = _call(client, tmp_path / "notes.png")
    assert outputs == [None, None, None] and status.startswith("Not a readable image (UnidentifiedImageError)")
    *outputs, status = _call(client, bottle[0], intrinsics="500,500,128")
    assert outputs == [None, None, None] and status == "Intrinsics must be four numbers fx,fy,cx,cy (pixels), got '500,500,128'."


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_the_page_draws_in_headless_chromium_without_console_errors(server, tmp_path):
    from tests.browser import load_page

    shot, errors = load_page(server[0], tmp_path / "page.png", size=(1280, 900))
    assert errors == []
    assert shot.std() > 10  # not a blank page
    orange = (shot[..., 0] > 230) & (shot[..., 1] > 90) & (shot[..., 1] < 150) & (shot[..., 2] < 80)
    assert orange.sum() > 5000  # the primary "Reconstruct" button (about 480 x 40 px) is drawn


def test_intrinsics_text_photo_size_and_the_glb_scene(tmp_path):
    assert np.allclose(parse_intrinsics("500, 510,320,240", 640, 480), [[500, 0, 320], [0, 510, 240], [0, 0, 1]])
    assert parse_intrinsics("", 640, 480)[0, 0] == pytest.approx(0.9 * 640)
    with pytest.raises(ValueError, match="focal lengths must be positive"):
        parse_intrinsics("0,500,320,240", 640, 480)
    rgb, K = shrink(np.zeros((2000, 3200, 3), np.uint8), parse_intrinsics("", 3200, 2000), max_side=1600)
    assert rgb.shape == (1000, 1600, 3) and np.allclose(K, parse_intrinsics("", 1600, 1000))
    box = trimesh.creation.box(extents=[0.1, 0.2, 0.05])
    box.apply_translation([0.01, 0.02, 0.5])
    scene = trimesh.load(write_glb(tmp_path / "s.glb", box, trimesh.creation.icosphere()))
    assert sorted(scene.geometry) == ["hand", "object"]
    obj = scene.geometry["object"]
    assert np.allclose(obj.bounds.mean(0), [0.01, -0.02, -0.5])  # camera frame turned to glTF's axes
    assert np.allclose(obj.visual.material.baseColorFactor[:3], [89, 158, 235])  # chord's object blue


def test_chord_app_help_lists_its_flags(capsys):
    with pytest.raises(SystemExit) as done:
        main(["app", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "--port" in text and "--host" in text and "127.0.0.1" in text and "--share" not in text


def test_chord_app_without_gradio_or_the_landmarker_exits_2(monkeypatch, capsys, tmp_path):
    assert main(["app", "--landmarker", str(tmp_path / "none.task")]) == 2
    assert "run `chord setup landmarker` once" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "gradio", None)
    monkeypatch.delitem(sys.modules, "chord.app")
    assert main(["app"]) == 2
    err = capsys.readouterr().err
    assert err == "chord: error: the web app needs gradio: pip install -e '.[app]'\n"
