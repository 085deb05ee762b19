"""``chord app``: the photo pipeline as a local web app (Gradio, served on 127.0.0.1 by default).

The page takes a photo (an upload, or one of the shipped examples with its true intrinsics), the
object's category and, optionally, the camera's intrinsics; it shows the meshes over the photo, a
rotatable 3D view of the object (blue) and the hand (skin), downloads of both meshes (camera frame,
metres) and a status line. Every request runs :func:`chord.recon.photo.reconstruct_image` with the
networks :func:`build_app` loaded once, one request at a time (the models are not thread-safe), each
writing into a new temporary folder. Bad input (no image, an unreadable file, no hand, malformed
intrinsics) is a message in the status line. Without intrinsics in the box the camera comes from the photo's
EXIF, else the default guess (:func:`chord.recon.camera.photo_camera`); the status line names its source. Nothing is fetched from the internet: gradio's
analytics are off and its front end (with local fonts) is served by the app itself.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

os.environ["GRADIO_ANALYTICS_ENABLED"] = "False"  # before gradio is imported: no calls home
if not os.environ.get("GRADIO_TEMP_DIR"):  # gradio's copies of uploads and results: in a folder removed at exit
    _GRADIO_TEMP = tempfile.mkdtemp(prefix="chord-app-gradio-")
    os.environ["GRADIO_TEMP_DIR"] = _GRADIO_TEMP
    atexit.register(shutil.rmtree, _GRADIO_TEMP, ignore_errors=True)

import gradio as gr  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import trimesh  # noqa: E402
from PIL import Image  # noqa: E402

from chord.data.comic_format import read_sample  # noqa: E402
from chord.demo import SHIPPED_EXAMPLES  # noqa: E402
from chord.recon.camera import photo_camera  # noqa: E402
from chord.recon.landmarks import HandLandmarker  # noqa: E402
from chord.recon.loading import LoadedModels  # noqa: E402
from chord.recon.photo import NoHandError, image_tensor, read_photo, reconstruct_image  # noqa: E402
from chord.recon.pipeline import PRESETS, ReconConfig, Reconstructor  # noqa: E402
from chord.viz.recon import HAND_RGB, OBJECT_RGB, write_reconstruction  # noqa: E402

EXAMPLES = ("bottle", "trigger_sprayer")
"""Shipped demo examples offered on the page (those MediaPipe finds the hand in)."""
KEEP = 4
"""Request folders kept (gradio copies the outputs into its own cache; older folders are removed)."""
MAX_UPLOAD_BYTES = 30 * 1024 * 1024
"""Largest upload accepted (gradio refuses larger ones before they are stored; :func:`read_upload` checks again)."""
MAX_SIDE = 1600
"""Photos with a longer side are downscaled to it first (with their intrinsics)."""
NO_IMAGE = "No image: upload a photo of a hand holding the object, or pick an example."
NO_HAND = ("No hand found in the photo: MediaPipe's hand landmarker saw none. Use a photo in which the hand "
           "holding the object is clearly visible.")
GLTF_FROM_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])
"""Camera frame (x right, y down, z ahead) -> glTF's (y up, z towards the viewer): a half turn about x."""


def format_intrinsics(K: np.ndarray) -> str:
    """``"fx,fy,cx,cy"`` of a (3,3) K, as the intrinsics box takes it."""
    return ",".join(f"{v:.6g}" for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))


def read_upload(upload: dict | str | Path) -> np.ndarray:
    """(H,W,3) uint8 RGB of an uploaded image (gradio's file payload or a path), upright as its EXIF says.

    Raises:
        ValueError: the file is not a readable image (the message says what to upload).
    """
    path = upload.get("path") if isinstance(upload, dict) else upload
    try:
        size = os.path.getsize(path) if path else 0
    except (OSError, TypeError):
        size = 0  # read_photo reports the missing file
    if size > MAX_UPLOAD_BYTES:
        raise ValueError(f"The file is {size / 2**20:.0f} MB, over the limit of {MAX_UPLOAD_BYTES / 2**20:.0f} MB: "
                         "upload a smaller JPEG, PNG or WebP photo.")
    try:
        return read_photo(path)
    except ValueError as e:
        why = str(e)
        raise ValueError(f"{why[:1].upper()}{why[1:]}: upload a JPEG, PNG or WebP photo.") from None


def shrink(rgb: np.ndarray, K: np.ndarray, max_side: int = MAX_SIDE) -> tuple[np.ndarray, np.ndarray]:
    """The photo and its K downscaled so the longer side is at most ``max_side`` (unchanged if it is)."""
    H, W = rgb.shape[:2]
    s = max_side / max(H, W)
    if s >= 1:
        return rgb, K
    size = (max(1, round(W * s)), max(1, round(H * s)))
    small = np.asarray(Image.fromarray(rgb).resize(size, Image.LANCZOS))
    scale = np.diag([size[0] / W, size[1] / H, 1.0])
    return small, scale @ K


def write_glb(path: Path, mesh: trimesh.Trimesh | None, hand_mesh: trimesh.Trimesh) -> Path:
    """The object (blue) and the hand (skin colour) as one glTF binary for the 3D view, in glTF's axes."""
    scene = trimesh.Scene()
    for name, part, rgb in (("object", mesh, OBJECT_RGB), ("hand", hand_mesh, HAND_RGB)):
        if part is None:
            continue
        m = trimesh.Trimesh(part.vertices, part.faces, process=False)
        m.apply_transform(GLTF_FROM_CAMERA)
        m.visual = trimesh.visual.TextureVisuals(material=trimesh.visual.material.PBRMaterial(
            name=name, baseColorFactor=[round(255 * c) for c in rgb] + [255], metallicFactor=0.0,
            roughnessFactor=0.8, doubleSided=True))
        scene.add_geometry(m, geom_name=name)
    path.write_bytes(scene.export(file_type="glb"))
    return path


def write_examples(folder: Path, categories: list[str]) -> list[list[str]]:
    """The :data:`EXAMPLES` the weights know as PNGs in ``folder``: rows (image path, category, intrinsics)."""
    rows = []
    for category in (c for c in EXAMPLES if c in categories):
        sample = read_sample(SHIPPED_EXAMPLES / "samples" / f"{category}-00000-g00-v00.npz")
        path = folder / f"{category}.png"
        Image.fromarray(sample["rgb"]).save(path)
        rows.append([str(path), category, format_intrinsics(sample["K"])])
    return rows


def new_folder(root: Path, keep: int = KEEP) -> Path:
    """A new request folder in ``root``, after removing all but the ``keep - 1`` newest earlier ones."""
    earlier = sorted(root.glob("request-*"), key=lambda p: p.stat().st_mtime)
    for old in earlier[: max(0, len(earlier) - (keep - 1))]:
        shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix="request-", dir=root))


def open_landmarker(path: str | Path | None) -> tuple[HandLandmarker | None, str]:
    """The hand landmarker (closed at exit), or None and the reason (no bundle, no mediapipe)."""
    try:
        landmarker = HandLandmarker(path)
    except (FileNotFoundError, ImportError, ValueError) as e:  # ValueError: a corrupt bundle
        return None, str(e)
    atexit.register(landmarker.close)  # mediapipe's own finaliser raises at interpreter exit
    return landmarker, ""


def build_app(models: LoadedModels, landmarker_path: str | Path | None = None,
              config: ReconConfig = PRESETS["default"]) -> gr.Blocks:
    """The web app around networks loaded once (:func:`chord.recon.loading.load_models`: G_N, G_S and the grasp
    pose, which places the object; IKNet too for ``config.hand_pose.ik == "iknet"``). Without a landmarker every
    request says how to set it up.
    Its API: ``/reconstruct`` (photo, category, intrinsics) -> (overlay, 3D view .glb, mesh files, status)."""
    reconstructor = Reconstructor(models.chord, models.hand, config)
    landmarker, landmarker_problem = open_landmarker(landmarker_path)
    lock = threading.Lock()
    root = tempfile.TemporaryDirectory(prefix="chord-app-")  # removed with the app (at exit at the latest)
    atexit.register(root.cleanup)  # users' meshes: removed at exit, a SIGTERM included (chord.cli stops on it)
    (Path(root.name) / "examples").mkdir()
    examples = write_examples(Path(root.name) / "examples", models.chord.categories)

    def reconstruct(photo_file: dict | None, category: str, intrinsics: str) -> tuple:
        """One request: the overlay PNG, the scene .glb, the mesh files and the status line."""
        nothing = (None, None, None)
        if photo_file is None:
            return *nothing, NO_IMAGE
        try:
            rgb = read_upload(photo_file)
            camera = photo_camera(photo_file.get("path"), rgb.shape[1], rgb.shape[0], intrinsics, "intrinsics box")
        except ValueError as e:
            return *nothing, str(e)
        if landmarker is None:
            return *nothing, f"The app cannot find hands: {landmarker_problem}"
        rgb, K = shrink(rgb, camera.K)
        with lock:
            start = time.perf_counter()
            try:
                photo = reconstruct_image(rgb, category, reconstructor, models, "landmarks", "grasp", K=K,
                                          landmarker=landmarker)
            except NoHandError:
                return *nothing, NO_HAND
            except ValueError as e:
                return *nothing, f"Cannot reconstruct: {e}"
            out = new_folder(Path(root.name))
            write_reconstruction(out, image_tensor(rgb), torch.from_numpy(photo.K).float(), photo.mesh,
                                 photo.hand_mesh)
            glb = write_glb(out / "scene.glb", photo.mesh, photo.hand_mesh)
            seconds = f"{time.perf_counter() - start:.1f} s"
        names = ("object.ply", "object.obj", "hand.ply", "hand.obj")
        files = [str(out / n) for n in names if (out / n).is_file()]
        side = "left hand (reconstructed mirrored)" if photo.left else "right hand"
        pose = f"object pose: {photo.object_pose_source}; camera: {camera.source}"
        if photo.mesh is None:
            status = f"No object surface found ({photo.message}); showing the hand only. {seconds}; {side}; {pose}."
        else:
            status = (f"Reconstructed a {category.replace('_', ' ')}: {len(photo.mesh.vertices):,} vertices, "
                      f"{seconds}; {side}; {pose}.")
        return str(out / "overlay.png"), str(glb), files, status

    categories = list(models.chord.categories)
    with gr.Blocks(title="chord: the held object in 3D", analytics_enabled=False) as app:
        gr.Markdown("## chord: the object in a hand, in 3D, from one photo\n"
                    "Upload a photo of a hand holding an object, choose its category and press **Reconstruct**. "
                    "Everything runs on this computer; the meshes are in the camera's frame, in metres.")
        with gr.Row():
            with gr.Column(scale=2):
                image = gr.Image(label="Photo", type="filepath", sources=["upload", "clipboard"], height=300)
                category = gr.Dropdown(categories, value="bottle" if "bottle" in categories else categories[0],
                                       label="Category")
                intrinsics = gr.Textbox(label="Intrinsics fx,fy,cx,cy (pixels)", value="",
                                        placeholder="empty: the photo's EXIF, else a 32 mm-equivalent lens (0.9 x the longer side)")
                button = gr.Button("Reconstruct", variant="primary")
                if examples:
                    gr.Examples(examples, [image, category, intrinsics],
                                label="Examples (chord's renders, with their true intrinsics)")
            with gr.Column(scale=3):
                status = gr.Textbox(label="Status", interactive=False, lines=2)
                with gr.Row():
                    overlay = gr.Image(label="Overlay: object blue, hand skin", type="filepath", interactive=False,
                                       height=300)
                    view = gr.Model3D(label="3D view (drag to rotate, scroll to zoom)", clear_color=(1, 1, 1, 1),
                                      camera_position=(90, 90, None), height=300)  # seen from the photo's camera
                files = gr.File(label="Meshes (.ply, .obj; camera frame, metres)", file_count="multiple",
                                interactive=False)
        # preprocess=False: the upload arrives as gradio's file payload and read_upload reports unreadable files
        button.click(reconstruct, [image, category, intrinsics], [overlay, view, files, status],
                     api_name="reconstruct", preprocess=False, concurrency_limit=1)
    return app


def serve(app: gr.Blocks, host: str = "127.0.0.1", port: int = 7860, block: bool = True,
          ready: Callable[[str], None] | None = None) -> str:
    """Serve ``app`` on ``host:port`` (no share link) and return its URL; ``ready(url)`` is called once it
    serves; with ``block``, returns only after Ctrl-C.

    Raises:
        OSError: the port is taken (or the host is not this computer's).
    """
    app.queue(default_concurrency_limit=1)
    _, url, _ = app.launch(server_name=host, server_port=port, share=False, prevent_thread_lock=True, quiet=True,
                           show_error=True, footer_links=["api"], max_file_size=MAX_UPLOAD_BYTES)
    if ready is not None:
        ready(url)
    if block:
        app.block_thread()
    return url
