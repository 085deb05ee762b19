"""The photo commands: ``chord reconstruct`` (one image), ``chord app`` (the local web app) and
``chord setup landmarker`` (MediaPipe's hand landmarker, once)."""

from __future__ import annotations

import sys
from pathlib import Path

from chord.cli.options import add_photo_model_options, atomic_dir, load_models
from chord.cli.registry import CLIError, Settings, command, group, resolve_config

RECONSTRUCT = (
    "The whole CHORD pipeline on one image of a hand holding an object of a known category. The hand: MediaPipe's "
    "hand landmarks lifted to 3D with the camera and fitted by the IK (--hand-from landmarks, the default; needs "
    "`chord setup landmarker` once), the preceding network (--hand-from preceding), or the hand model parameters "
    "of --hand-json. The object prior's pose: --object-pose, else the preceding network when one is given, else "
    "the category's typical grasp relative to the fitted hand (--object-from). Then the hand-centred crop, the "
    "hand and prior maps, G_N, G_S and coarse-to-fine marching cubes. A left hand is reconstructed in the mirrored "
    "photo and mirrored back. Writes OUT/object.ply and .obj, hand.ply and .obj (camera frame, metres), "
    "overlay.png and two_views.png (and turntable.gif with --turntable). A photo with no hand, an unreadable file "
    "or an unknown category exits with status 2; an image where no surface is found writes no mesh and exits with "
    "status 1. Without --K the camera has focal length 0.9 x the image's longer side and its principal point at "
    "the centre."
)


def _reconstruct_arguments(p) -> None:
    p.add_argument("image", type=Path, help="the image (PNG, JPEG, ...)")
    p.add_argument("--category", required=True, help="the object's category: mug, bottle, box, knife, camera, "
                   "trigger_sprayer")
    p.add_argument("--K", default=None, help="intrinsics fx,fy,cx,cy in pixels (default: see above)")
    p.add_argument("--hand-json", type=Path, default=None,
                   help="JSON with hand_pose (16x3 axis-angle), hand_shape (10) and hand_transl (3): the hand to use "
                   "(the open hand model's parameters, camera frame, metres)")
    p.add_argument("--hand-from", choices=("landmarks", "preceding"), default="landmarks",
                   help="where the hand comes from without --hand-json (default: landmarks, MediaPipe's)")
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
    object_from = args.object_from
    if args.object_pose is not None:
        object_from = read_json_array(args.object_pose, "T_cam_obj", (4, 4))
    elif object_from == "auto":  # the typical grasp places the prior closer than the shipped network (docs/models.md)
        object_from = "preceding" if args.preceding is not None else "grasp"
    return hand_from, object_from


def _image_and_K(args):
    """The image as (H,W,3) uint8 RGB and its (3,3) K (``--K``, else the photo default)."""
    from chord.recon.photo import parse_intrinsics, read_photo

    try:
        rgb = read_photo(args.image)
    except ValueError as e:
        raise CLIError(f"{args.image}: {e}") from None
    try:
        return rgb, parse_intrinsics(args.K, rgb.shape[1], rgb.shape[0])
    except ValueError as e:
        raise CLIError(f"--K: {e}") from None


@command("reconstruct", help="reconstruct the hand-held object of one image or photo: meshes, overlay, two views",
         description=RECONSTRUCT, arguments=_reconstruct_arguments, replaces_out=True,
         settings=Settings(_recon_presets, "default", "recon", what="the extraction and IK (ReconConfig)",
                           example="levels=2 hand_pose.ik=iknet"))
def cmd_reconstruct(args) -> int:
    """``chord reconstruct``: the whole pipeline on one image."""
    from chord.objects.categories import category_names
    from chord.recon.loading import networks_needed
    from chord.recon.photo import NoHandError, reconstruct_image, source_names
    from chord.recon.pipeline import Reconstructor

    if args.category not in category_names():  # normalised by check_common_arguments
        raise CLIError(f"unknown category {args.category!r}; choose one of {', '.join(category_names())}")
    config = resolve_config(args)
    rgb, K = _image_and_K(args)
    hand_from, object_from = _sources(args)
    models = load_models(args, networks_needed(*source_names(hand_from, object_from), config.hand_pose.ik))
    try:
        photo = reconstruct_image(rgb, args.category, Reconstructor(models.chord, models.hand, config), models,
                                  hand_from, object_from, K=K, landmarker=args.landmarker)
    except (NoHandError, FileNotFoundError, ImportError, ValueError) as e:
        if not isinstance(e, ImportError) and not (isinstance(hand_from, str) and hand_from == "landmarks"):
            raise
        raise CLIError(f"{args.image}: {e}") from None  # the photo's landmarks: no hand, no mediapipe, no bundle
    if photo.mesh is None:
        print(f"chord: {args.image}: {photo.message}; wrote no mesh", file=sys.stderr)
        return 1
    written = _write_outputs(args, rgb, photo, models.weights.entries)
    print(f"reconstructed a {args.category} ({len(photo.mesh.vertices)} vertices, {sum(photo.seconds.values()):.2f} s; "
          f"{'left hand, mirrored; ' if photo.left else ''}object pose: {photo.object_pose_source}): wrote "
          f"{', '.join(p.name for p in written)} to {args.out}")
    return 0


def _write_outputs(args, rgb, photo, weights: list[dict]) -> list[Path]:
    """``chord reconstruct``'s files in ``--out`` (written whole at the end); returns their paths."""
    import json

    import torch

    from chord.recon.photo import image_tensor
    from chord.viz.recon import HAND_RGB, OBJECT_RGB, write_reconstruction

    with atomic_dir(args.out, "chord reconstruct") as out:
        written = write_reconstruction(out, image_tensor(rgb), torch.from_numpy(photo.K).float(), photo.mesh,
                                       photo.hand_mesh)
        if args.turntable:
            from chord.viz.turntable import write_turntable_gif

            written.append(write_turntable_gif(out / "turntable.gif", [(photo.mesh, OBJECT_RGB),
                                                                      (photo.hand_mesh, HAND_RGB)]))
        (out / "weights.json").write_text(json.dumps({"image": str(args.image), "weights": weights}, indent=2))
        written.append(out / "weights.json")
    return written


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
