"""The photo commands: ``chord reconstruct`` (one image), ``chord app`` (the local web app) and
``chord setup landmarker`` (MediaPipe's hand landmarker, once)."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from chord.cli.options import add_photo_model_options, atomic_dir, load_models
from chord.cli.registry import CLIError, Settings, command, group, resolve_config

RECONSTRUCT = (
    "The whole CHORD pipeline on images of a hand holding an object of a known category. The hand: MediaPipe's "
    "hand landmarks lifted to 3D with the camera and fitted by the IK (--hand-from landmarks, the default; needs "
    "`chord setup landmarker` once), the preceding network (--hand-from preceding), or the hand model parameters "
    "of --hand-json. With several hands in a photo the largest is used (the holding hand is the one nearest the "
    "camera; the hands found are listed) unless --hand-index or --hand-side names another. The object prior's "
    "pose: --object-pose, else the preceding network when one is given, else the category's typical grasp "
    "relative to the fitted hand (--object-from). Then the hand-centred crop, the hand and prior maps, G_N, G_S "
    "and coarse-to-fine marching cubes. A left hand is reconstructed in the mirrored photo and mirrored back. The "
    "camera: --K, else the photo's EXIF (its 35 mm-equivalent focal length on the diagonal, else its focal length "
    "and sensor resolution), else focal length 0.9 x the image's longer side; the principal point at the centre; "
    "its source is printed and written to camera.json. One image: writes OUT/object.ply and .obj, hand.ply and "
    ".obj (camera frame, metres), overlay.png, two_views.png, camera.json and weights.json (and turntable.gif "
    "with --turntable); a photo with no hand, an unreadable file, a hand index or side not found or an unknown "
    "category exits with status 2; an image where no surface is found writes no mesh and exits with status 1. "
    "Several images or a folder (its image files, sorted): the same files in OUT/<image name>/ for each photo "
    "(plus input.png), one line per photo, OUT/report.html with the input, the overlay and a rotatable 3D view of "
    "each; a photo that fails (unreadable, no hand, no surface) is named and the others go on; the exit status is "
    "1 when any failed."
)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff")
"""The files of a folder ``chord reconstruct`` reads (case-insensitive)."""


def _reconstruct_arguments(p) -> None:
    p.add_argument("images", nargs="+", type=Path, metavar="IMAGE",
                   help="the image (PNG, JPEG, ...), or several, or folders of them")
    p.add_argument("--category", required=True, help="the object's category: mug, bottle, box, knife, camera, "
                   "trigger_sprayer")
    p.add_argument("--K", default=None, help="intrinsics fx,fy,cx,cy in pixels (default: the EXIF's, else 0.9 x "
                   "the longer side; see above)")
    p.add_argument("--hand-json", type=Path, default=None,
                   help="JSON with hand_pose (16x3 axis-angle), hand_shape (10) and hand_transl (3): the hand to use "
                   "(the open hand model's parameters, camera frame, metres)")
    p.add_argument("--hand-from", choices=("landmarks", "preceding"), default="landmarks",
                   help="where the hand comes from without --hand-json (default: landmarks, MediaPipe's)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--hand-index", type=int, default=None, metavar="N",
                       help="with several hands: reconstruct MediaPipe's hand N (0: the most confident; as listed)")
    which.add_argument("--hand-side", choices=("left", "right"), default=None,
                       help="with several hands: reconstruct the largest hand of this side")
    p.add_argument("--object-pose", type=Path, default=None, help="JSON with T_cam_obj (4x4): the prior's pose to use")
    p.add_argument("--object-from", choices=("auto", "grasp", "preceding"), default="auto",
                   help="where the prior's pose comes from without --object-pose: the preceding network or the "
                   "category's typical grasp (default auto: preceding when --preceding is given, else grasp, which "
                   "places the prior closer than the shipped network: docs/models.md)")
    add_photo_model_options(p)
    p.add_argument("--preceding", type=Path, default=None,
                   help="preceding-model checkpoint (default: the shipped one; used by --hand-from preceding and "
                   "--object-from preceding)")
    p.add_argument("--turntable", action="store_true", help="also write turntable.gif: the meshes turning")
    p.add_argument("--no-progress", action="store_true", help="no progress bar over several images")
    p.add_argument("--out", type=Path, required=True, help="output folder")


def _recon_presets():
    from chord.recon.pipeline import PRESETS

    return PRESETS


def read_json_array(path: Path, key: str, shape: tuple[int, ...]):
    """``key`` of the JSON object in ``path`` as a float64 array of ``shape``."""
    import json

    import numpy as np

    try:
        value = np.asarray(json.loads(Path(path).read_text())[key], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CLIError(f"{path}: needs a JSON object with {key!r} ({type(e).__name__}: {e})") from None
    if value.shape != shape:
        raise CLIError(f"{path}: {key!r} must have shape {list(shape)}, got {list(value.shape)}")
    return value


def _sources(args):
    """``(hand_from, object_from)`` of :func:`chord.recon.photo.reconstruct_image` from the flags."""
    from chord.recon.photo import GivenHand

    hand_from = args.hand_from
    if args.hand_json is not None:
        hand_from = GivenHand(*(read_json_array(args.hand_json, k, s) for k, s in
                                (("hand_pose", (16, 3)), ("hand_shape", (10,)), ("hand_transl", (3,)))))
    if (args.hand_index is not None or args.hand_side is not None) and hand_from != "landmarks":
        raise CLIError("--hand-index and --hand-side choose among MediaPipe's hands: they need --hand-from landmarks "
                       "and no --hand-json")
    object_from = args.object_from
    if args.object_pose is not None:
        object_from = read_json_array(args.object_pose, "T_cam_obj", (4, 4))
    elif object_from == "auto":  # the typical grasp places the prior closer than the shipped network (docs/models.md)
        object_from = "preceding" if args.preceding is not None else "grasp"
    return hand_from, object_from


def photo_paths(paths: list[Path]) -> list[Path]:
    """The images named: files as given, folders as their :data:`IMAGE_SUFFIXES` files (sorted; hidden ones left
    out), in order.

    Raises:
        CLIError: a path that does not exist, or a folder without image files.
    """
    found = []
    for path in paths:
        if path.is_dir():
            images = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                            and not p.name.startswith("."))
            if not images:
                raise CLIError(f"{path}: a folder without image files ({', '.join(IMAGE_SUFFIXES)})")
            found += images
        elif path.exists():
            found.append(path)
        else:
            raise CLIError(f"{path}: no such file or folder")
    return found


def result_names(paths: list[Path], taken: tuple[str, ...] = ()) -> list[str]:
    """One folder name per image: its stem, made unique with ``-2``, ``-3``, ... where stems (or ``taken``) collide."""
    used, names = set(taken), []
    for path in paths:
        name, k = path.stem, 1
        while name in used:
            k += 1
            name = f"{path.stem}-{k}"
        used.add(name)
        names.append(name)
    return names


def _image_and_camera(args, path: Path):
    """The image as (H,W,3) uint8 RGB and its :class:`chord.recon.camera.PhotoCamera` (``--K``, EXIF, default)."""
    from chord.recon.camera import photo_camera
    from chord.recon.photo import read_photo

    try:
        rgb = read_photo(path)
    except ValueError as e:
        raise CLIError(f"{path}: {e}") from None
    try:
        return rgb, photo_camera(path, rgb.shape[1], rgb.shape[0], args.K)
    except ValueError as e:
        raise CLIError(f"--K: {e}") from None


def _hands_line(photo) -> str | None:
    """The line naming the hands found and the one reconstructed, where there were several; else None."""
    from chord.recon.photo import describe_hands

    if photo.hand_index is None or len(photo.hands) < 2:
        return None
    return f"{len(photo.hands)} hands found: {describe_hands(photo.hands)}; reconstructed #{photo.hand_index}"


class _Run:
    """What every image of one ``chord reconstruct`` shares: the flags, the sources, the models, the landmarker."""

    def __init__(self, args, config):
        from chord.recon.loading import networks_needed
        from chord.recon.photo import source_names
        from chord.recon.pipeline import Reconstructor

        self.args = args
        self.hand_from, self.object_from = _sources(args)
        self.models = load_models(args, networks_needed(*source_names(self.hand_from, self.object_from),
                                                        config.hand_pose.ik))
        self.reconstructor = Reconstructor(self.models.chord, self.models.hand, config)

    def reconstruct(self, path: Path, rgb, camera, landmarker):
        """:func:`chord.recon.photo.reconstruct_image` on one image; its problems as a CLIError naming ``path``."""
        from chord.recon.photo import HandChoiceError, NoHandError, reconstruct_image

        args = self.args
        try:
            return reconstruct_image(rgb, args.category, self.reconstructor, self.models, self.hand_from,
                                     self.object_from, K=camera.K, landmarker=landmarker, hand_index=args.hand_index,
                                     hand_side=args.hand_side)
        except (NoHandError, FileNotFoundError, ImportError, ValueError) as e:
            landmarks = isinstance(self.hand_from, str) and self.hand_from == "landmarks"
            if not isinstance(e, (ImportError, HandChoiceError)) and not landmarks:
                raise
            raise CLIError(f"{path}: {e}") from None  # the photo's landmarks: no hand, no mediapipe, no bundle

    def write(self, folder: Path, path: Path, rgb, camera, photo, with_input: bool = False) -> list[Path]:
        """One image's files in ``folder`` (see :data:`RECONSTRUCT`); returns their paths."""
        import json

        import torch
        from PIL import Image

        from chord.recon.photo import image_tensor
        from chord.viz.contact_sheet import save_image_atomic
        from chord.viz.recon import HAND_RGB, OBJECT_RGB, write_reconstruction

        written = write_reconstruction(folder, image_tensor(rgb), torch.from_numpy(photo.K).float(), photo.mesh,
                                       photo.hand_mesh)
        if self.args.turntable:
            from chord.viz.turntable import write_turntable_gif

            written.append(write_turntable_gif(folder / "turntable.gif", [(photo.mesh, OBJECT_RGB),
                                                                         (photo.hand_mesh, HAND_RGB)]))
        if with_input:
            written.append(save_image_atomic(Image.fromarray(rgb), folder / "input.png"))
        (folder / "camera.json").write_text(json.dumps({"image": str(path), **camera.to_json()}, indent=2))
        (folder / "weights.json").write_text(json.dumps({"image": str(path), "weights": self.models.weights.entries},
                                                        indent=2))
        return [*written, folder / "camera.json", folder / "weights.json"]


def _summary(photo, category: str) -> str:
    """What was reconstructed: the vertices, the time, the hand's side, the object pose's source."""
    return (f"a {category} ({len(photo.mesh.vertices)} vertices, {sum(photo.seconds.values()):.2f} s; "
            f"{'left hand, mirrored; ' if photo.left else ''}object pose: {photo.object_pose_source})")


@contextlib.contextmanager
def _landmarker(run: _Run):
    """MediaPipe's hand landmarker opened once for every image (None where the hand does not come from it)."""
    from chord.recon.landmarks import HandLandmarker

    if not (isinstance(run.hand_from, str) and run.hand_from == "landmarks"):
        yield None
        return
    try:
        landmarker = HandLandmarker(run.args.landmarker)
    except ImportError as e:  # FileNotFoundError (the set-up hint) and ValueError (a bad bundle): one line as they are
        raise CLIError(str(e)) from None
    with landmarker:
        yield landmarker


@command("reconstruct", help="reconstruct the hand-held object of photos: meshes, overlay, two views (a report for "
         "several)", description=RECONSTRUCT, arguments=_reconstruct_arguments, replaces_out=True,
         settings=Settings(_recon_presets, "default", "recon", what="the extraction and IK (ReconConfig)",
                           example="levels=2 hand_pose.ik=iknet"))
def cmd_reconstruct(args) -> int:
    """``chord reconstruct``: the whole pipeline on one image, or on several into a folder each and a report."""
    from chord.objects.categories import category_names

    if args.category not in category_names():  # normalised by check_common_arguments
        raise CLIError(f"unknown category {args.category!r}; choose one of {', '.join(category_names())}")
    config = resolve_config(args)
    if len(args.images) > 1 or args.images[0].is_dir():
        return _reconstruct_many(args, photo_paths(args.images), config)
    path = args.images[0]
    rgb, camera = _image_and_camera(args, path)
    run = _Run(args, config)
    with _landmarker(run) as landmarker:
        photo = run.reconstruct(path, rgb, camera, landmarker)
    print(f"camera: {camera.describe()}")
    if (line := _hands_line(photo)) is not None:
        print(line)
    if photo.mesh is None:
        print(f"chord: {path}: {photo.message}; wrote no mesh", file=sys.stderr)
        return 1
    with atomic_dir(args.out, "chord reconstruct") as out:
        written = run.write(out, path, rgb, camera, photo)
    print(f"reconstructed {_summary(photo, args.category)}: wrote {', '.join(p.name for p in written)} to {args.out}")
    return 0


def _reconstruct_many(args, paths: list[Path], config) -> int:
    """``chord reconstruct`` on several images: a folder each in ``--out``, a line each, ``report.html``; a photo
    that fails is named and skipped. Returns 1 when any failed, else 0."""
    from tqdm import tqdm

    from chord.viz.report import PLOTLY_JS, REPORT, write_report

    run = _Run(args, config)
    names = result_names(paths, taken=(PLOTLY_JS, REPORT))
    examples, failed = [], []
    with _landmarker(run) as landmarker, atomic_dir(args.out, "chord reconstruct") as out:
        bar = tqdm(list(zip(paths, names, strict=True)), desc="reconstruct", unit="photo", disable=args.no_progress,
                   dynamic_ncols=True)
        for path, name in bar:
            try:
                rgb, camera = _image_and_camera(args, path)
                photo = run.reconstruct(path, rgb, camera, landmarker)
                if photo.mesh is None:
                    raise CLIError(f"{path}: {photo.message}")
            except CLIError as e:
                failed.append((path, str(e).removeprefix(f"{path}: ")))
                tqdm.write(f"{path}: failed: {failed[-1][1]}")
                continue
            run.write(out / name, path, rgb, camera, photo, with_input=True)
            hands = _hands_line(photo)
            note = f"{_summary(photo, args.category)}; camera {camera.describe()}" + (f"; {hands}" if hands else "")
            tqdm.write(f"{path}: {note} -> {args.out / name}")
            label = path.name if name == path.stem else f"{path.name} ({name}/)"  # a stem met before: its folder
            examples.append({"name": label, "image": Path(name, "input.png"), "overlay": Path(name, "overlay.png"),
                             "metrics": None, "mesh": photo.mesh, "hand": photo.hand_mesh, "note": note})
        intro = (f"chord reconstruct on {len(paths)} photos ({args.category.replace('_', ' ')}): "
                 f"{len(examples)} reconstructed" + "".join(f"; {p.name} failed: {why}" for p, why in failed) +
                 ". Blue: the reconstruction; skin: the hand. Drag to rotate, scroll to zoom.")
        write_report(out, examples, title="chord reconstruct", intro=intro)
    print(f"reconstructed {len(examples)} of {len(paths)} photos into {args.out} (report: {args.out / REPORT})")
    if failed:
        print(f"chord: {len(failed)} of {len(paths)} photos failed: {', '.join(str(p) for p, _ in failed)}",
              file=sys.stderr)
        return 1
    return 0


APP = (
    "Serve chord in the browser (Gradio; local only, nothing is fetched from the internet): upload a photo of a "
    "hand holding an object or pick an example, choose the category (and optionally the camera's intrinsics), and "
    "get the meshes over the photo, a rotatable 3D view of the object and the hand, the meshes to download (.ply, "
    ".obj; camera frame, metres) and a status line. The hand comes from MediaPipe's landmarks (run `chord setup "
    "landmarker` once), the object's pose from the category's typical grasp. The networks load once at start; "
    "requests run one at a time. Ctrl-C stops the server."
)


def _app_arguments(p) -> None:
    p.add_argument("--port", type=int, default=7860, help="TCP port to serve on (default 7860)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this computer only; 0.0.0.0 opens it to your "
                   "network, without any login)")
    add_photo_model_options(p)


@command("app", help="a local web app: upload a photo, get the object's 3D mesh (needs pip install -e '.[app]')",
         description=APP, arguments=_app_arguments)
def cmd_app(args) -> int:
    """``chord app``: the local web app, served until Ctrl-C."""
    from chord.recon.landmarks import HandLandmarker

    try:
        from chord.app import build_app, serve
    except ImportError as e:
        if e.name not in ("gradio", "gradio_client"):
            raise
        raise CLIError("the web app needs gradio: pip install -e '.[app]'") from None
    try:
        HandLandmarker(args.landmarker).close()  # fail now, not on the first photo (FileNotFoundError: set-up hint)
    except ImportError as e:
        raise CLIError(str(e)) from None
    app = build_app(load_models(args, ("chord", "grasp-pose")), args.landmarker)
    try:
        serve(app, args.host, args.port, ready=lambda url: print(f"chord app: serving on {url} (Ctrl-C stops it)",
                                                                  flush=True))
    except OSError as e:
        raise CLIError(f"cannot serve on {args.host}:{args.port}: {str(e).split('. ')[0]}; try another --port") from None
    return 0


group("setup", "one-time set-up of optional parts (the photo hand landmarker)")


def _landmarker_arguments(p) -> None:
    p.add_argument("--out", type=Path, default=None, help="bundle path (default: see above)")
    p.add_argument("--wheel", type=Path, default=None, help="use this already downloaded mediapipe 0.10.21 wheel")


@command("setup landmarker", help="MediaPipe's hand landmarker models for photos, from the package registry",
         description="Downloads the mediapipe 0.10.21 wheel with pip (no model hub; newer wheels carry no models) "
         "and packs its palm detector and hand landmark model into the .task bundle `chord reconstruct` reads "
         "(default place: $CHORD_HAND_LANDMARKER, else ~/.cache/chord/hand_landmarker.task). Photos also need the "
         "mediapipe package itself: pip install -e '.[photo]'.",
         arguments=_landmarker_arguments)
def cmd_setup_landmarker(args) -> int:
    """``chord setup landmarker``: the hand landmarker's models from the mediapipe 0.10.21 wheel."""
    from chord.recon.landmarks import build_bundle, default_bundle, install_landmarker

    out = args.out or default_bundle()
    try:
        if args.wheel is not None:
            print(f"wrote {build_bundle(args.wheel, out)}")
        else:
            install_landmarker(out)
    except (ValueError, RuntimeError) as e:
        raise CLIError(str(e)) from None
    return 0
