"""The README's photo figure: ``chord reconstruct``'s photo path on the shipped examples MediaPipe finds a hand in.

Usage: .venv/bin/python scripts/make_photo_figure.py [--out docs/photo_example.png]

Per example (the bottle, the same image mirrored: a left hand, the trigger sprayer) one row:
the input, the overlay of the reconstruction (blue) and the fitted hand, the reconstruction
with the hand from the camera and from the side, and the ground truth (green) the same way.
Prints per row the Chamfer distance and F@10mm against the ground truth and the errors of the
hand (mean vertex distance) and of the object centre, as in the README.
Needs mediapipe and ``chord setup landmarker``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.demo import SHIPPED_EXAMPLES
from chord.metrics.chamfer import surface_distances
from chord.recon.landmarks import HandLandmarker
from chord.recon.loading import load_models
from chord.recon.photo import image_tensor, reconstruct_image
from chord.recon.pipeline import Reconstructor
from chord.viz.contact_sheet import grid_image, save_image_atomic
from chord.viz.recon import HAND_RGB, OBJECT_RGB, overlay, two_views

TARGET_RGB = (0.45, 0.8, 0.45)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/photo_example.png"), help="output PNG")
    args = ap.parse_args()
    models = load_models({"chord", "grasp-pose"})  # the shipped G_N, G_S and grasp pose
    reconstructor = Reconstructor(models.chord, models.hand)
    tiles, labels = [], []
    with HandLandmarker() as landmarker:
        for category, mirror in (("bottle", False), ("bottle", True), ("trigger_sprayer", False)):
            d = np.load(SHIPPED_EXAMPLES / "samples" / f"{category}-00000-g00-v00.npz")
            inst = np.load(SHIPPED_EXAMPLES / "instances" / f"{category}-00000.npz")
            T, rgb, K = d["T_cam_obj"], d["rgb"], d["K"].copy()
            target = trimesh.Trimesh(inst["vertices"] @ T[:3, :3].T + T[:3, 3], inst["faces"], process=False)
            true_hand = d["hand_verts_cam"].astype(np.float64)
            if mirror:
                rgb, K[0, 2] = rgb[:, ::-1], rgb.shape[1] - K[0, 2]
                target = trimesh.Trimesh(target.vertices * [-1, 1, 1], target.faces[:, ::-1], process=False)
                true_hand = true_hand * [-1, 1, 1]
            r = reconstruct_image(rgb, category, reconstructor, models, K=K, landmarker=landmarker)
            s = surface_distances(r.mesh, target)
            hand_mm = np.linalg.norm(r.hand_mesh.vertices - true_hand, axis=1).mean() * 1000
            centre_mm = np.linalg.norm(r.mesh.bounds.mean(0) - target.bounds.mean(0)) * 1000
            name = f"{category.replace('_', ' ')}{' (mirrored: left hand)' if mirror else ''}"
            print(f"{name}: CD {s.chamfer_mm2:.0f} mm^2, F@10mm {s.fscore_10mm:.2f}, hand {hand_mm:.0f} mm, "
                  f"object centre {centre_mm:.0f} mm off")
            image = image_tensor(rgb)
            ours = [(r.mesh, OBJECT_RGB), (r.hand_mesh, HAND_RGB)]
            truth = [(target, TARGET_RGB), (trimesh.Trimesh(true_hand, r.hand_mesh.faces, process=False), HAND_RGB)]
            views, gt_views = two_views(ours), two_views(truth)
            tiles += [np.asarray(rgb), overlay(image, torch.from_numpy(K).float(), ours),
                      views[:, :256], views[:, 256:], gt_views[:, :256], gt_views[:, 256:]]
            labels += [name, f"overlay: CD {s.chamfer_mm2:.0f} mm2", "ours, camera view", "ours, side view",
                       "truth, camera view", "truth, side view"]
    save_image_atomic(grid_image(tiles, labels, columns=6), args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
