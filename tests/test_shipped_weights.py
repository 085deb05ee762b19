"""The weights shipped in the package: present, checksummed, loadable, within the budget."""

from __future__ import annotations

import torch

from chord.hand import load_hand_model
from chord.io.weights import BUDGET_BYTES, WEIGHTS_DIR, read_manifest, shipped_weights
from chord.models.iknet import HandPoseConfig, keypoints_to_hand, load_iknet, synthetic_hands


def test_the_shipped_weights_match_their_manifest_and_stay_within_the_budget():
    entries = read_manifest()
    assert "iknet" in {e["name"] for e in entries}
    assert sum((WEIGHTS_DIR / e["file"]).stat().st_size for e in entries) < BUDGET_BYTES
    for e in entries:
        assert {"file", "kind", "sha256", "config", "data_command", "training", "test_metrics"} <= set(e)
        assert e["training"]["seconds"] > 0 and e["training"]["hardware"] and e["training"]["command"]
        assert shipped_weights(e["name"]).name == e["file"]  # the SHA-256 matches


def test_the_shipped_iknet_fits_held_out_hands_to_about_a_millimetre():
    hand = load_hand_model()
    net = load_iknet(shipped_weights("iknet"), hand)
    test = synthetic_hands(hand, 64, torch.Generator().manual_seed(123))
    fit = keypoints_to_hand(test["joints_cam"].double(), hand, HandPoseConfig(ik="iknet"), net)
    with torch.no_grad():
        j = hand(fit.pose, fit.shape, fit.transl).joints
    err = (j - test["joints_cam"].double()).norm(dim=-1).mean().item() * 1000.0
    assert err < 2.0  # measured when shipped: 0.85 mm on 256 held-out hands


def test_the_shipped_chord_networks_reconstruct_a_generated_sample(tiny_dataset):
    import trimesh

    from chord.data.comic import ComicDataset
    from chord.metrics.chamfer import surface_distances
    from chord.objects.categories import category_names
    from chord.recon.models import load_chord
    from chord.recon.pipeline import Reconstructor, estimate_from_sample

    models = load_chord(shipped_weights("chord-gn"), shipped_weights("chord-gs"))
    assert models.categories == list(category_names()) and models.image_size == 128
    hand = load_hand_model()
    ds = ComicDataset(tiny_dataset, "test", sdf_points=0)
    s = ds[0]
    est = estimate_from_sample(s, hand)
    rec = Reconstructor(models, hand).reconstruct(s["image"], s["K"], est)
    assert rec.mesh is not None
    target = ds.instance_mesh(s["instance_id"]).apply_transform(s["T_cam_obj"].double().numpy())
    prior = models.priors[s["category"]].copy().apply_transform(est.T_cam_prior)
    got, ref = surface_distances(rec.mesh, target), surface_distances(prior, target)
    # measured when shipped (box-00000-g00-v00): F@10mm 0.67, CD 271 mm^2 against the posed prior's 918
    assert isinstance(rec.mesh, trimesh.Trimesh) and got.fscore_10mm > 0.5
    assert got.chamfer_mm2 < 0.5 * ref.chamfer_mm2


def test_the_shipped_preceding_network_loads_from_int8_and_estimates_a_generated_sample(tiny_dataset):
    from chord.data.augment import hand_crop
    from chord.data.comic import ComicDataset
    from chord.io.torch_file import read_torch_file
    from chord.objects.categories import category_names
    from chord.recon.models import load_preceding

    path = shipped_weights("preceding")
    assert read_torch_file(path, "weights")["storage"] == "int8"
    entry = {e["name"]: e for e in read_manifest()}["preceding"]
    for metrics in entry["test_metrics"].values():  # the evaluations it was shipped with (IK optim, iknet)
        m = metrics["model"]["overall"]
        assert m["mpjpe_rr_mm"]["median"] < 0.7 * metrics["reference"]["overall"]["mpjpe_rr_mm"]["median"]
    model = load_preceding(path).eval()
    c = model.config
    s = hand_crop(ComicDataset(tiny_dataset, "test", sdf_points=0)[0], c.input_size, c.crop_expand)
    with torch.no_grad():
        out = model({"image": s["image"][None], "K": s["K"][None],
                     "category_index": torch.tensor([category_names().index(s["category"])])})
    R = out.R_cam_obj[0]
    torch.testing.assert_close(R.T @ R, torch.eye(3), atol=1e-4, rtol=0)
    rr = (out.joints_cam[0] - out.joints_cam[0, :1]) - (s["joints_cam"] - s["joints_cam"][:1])
    assert torch.isfinite(out.joints_cam).all() and rr.norm(dim=-1).mean() < 0.2  # root-relative, metres
    assert 0.1 < out.joints_cam[0, 0, 2].item() < 2.0  # a wrist in front of the camera
