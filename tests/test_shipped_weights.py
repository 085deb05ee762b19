"""The weights shipped in the package: present, checksummed, within the budget, giving the outputs they were shipped
with, and better than the trivial references where a generated sample can show it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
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
    fit = keypoints_to_hand(test.joints_cam.double(), hand, HandPoseConfig(ik="iknet"), net)
    with torch.no_grad():
        j = hand(fit.pose, fit.shape, fit.transl).joints
    err = (j - test.joints_cam.double()).norm(dim=-1).mean().item() * 1000.0
    assert err < 2.0  # measured when shipped: 0.85 mm on 256 held-out hands


def test_the_shipped_chord_networks_beat_the_posed_prior_on_generated_samples(tiny_dataset):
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
    samples = [ds[i] for i in range(len(ds))]
    samples = [next(s for s in samples if s["category"] == c) for c in ("box", "bottle")]  # a view of each
    estimates = [estimate_from_sample(s, hand) for s in samples]
    recs = Reconstructor(models, hand).reconstruct_many([s["image"] for s in samples], [s["K"] for s in samples],
                                                         estimates)
    for s, est, rec in zip(samples, estimates, recs, strict=True):
        assert isinstance(rec.mesh, trimesh.Trimesh), s["sample_id"]
        target = ds.instance_mesh(s["instance_id"]).apply_transform(s["T_cam_obj"].double().numpy())
        prior = models.priors[s["category"]].copy().apply_transform(est.T_cam_prior)
        got, ref = surface_distances(rec.mesh, target), surface_distances(prior, target)
        # the trivial reference: the category's prior at the true pose. Measured (2026-12-21, two generator
        # versions): CD 0.44-0.57 of the prior's on the box, 0.59-0.63 on the bottle; F@10mm 0.38-0.53 against the
        # prior's 0.03 (box), 0.82-0.84 against 0.77 (bottle)
        assert got.chamfer_mm2 < 0.75 * ref.chamfer_mm2, s["sample_id"]
        assert got.fscore_10mm > ref.fscore_10mm + 0.03, s["sample_id"]


EXPECTED = Path(__file__).with_name("shipped_outputs.json")
"""The shipped networks' outputs on fixed inputs, recorded when they were shipped (``python -m
tests.test_shipped_weights --write`` records them again, for new weights)."""


def shipped_outputs() -> dict[str, list]:
    """The shipped networks' outputs on fixed inputs: IKNet on four seeded synthetic hands; the preceding network on
    the first shipped demo example's hand crop; G_N and G_S through the pipeline (its batch building included) on
    that example with its true poses, G_N's raw maps at an 8x8 grid of pixels and G_S's SDF at 32 seeded points
    around the prior. Flat lists of floats, by name."""
    from chord.data.augment import hand_crop
    from chord.data.comic import ComicDataset
    from chord.demo import SHIPPED_EXAMPLES
    from chord.models.batches import preceding_sample
    from chord.recon.models import load_chord, load_preceding
    from chord.recon.pipeline import Reconstructor, estimate_from_sample

    hand = load_hand_model()
    out = {}
    with torch.no_grad():
        hands = synthetic_hands(hand, 4, torch.Generator().manual_seed(123))
        ik = load_iknet(shipped_weights("iknet"), hand)(hands)
        out["iknet.pose"], out["iknet.shape"] = ik.pose, ik.shape
        sample = ComicDataset(SHIPPED_EXAMPLES, "train", sdf_points=0)[0]
        model = load_preceding(shipped_weights("preceding")).eval()
        crop = hand_crop(sample, model.config.input_size, model.config.crop_expand)
        pre = model(preceding_sample(crop["image"], crop["K"], crop["category"]).batched())
        out["preceding.joints_cam"], out["preceding.R_cam_obj"] = pre.joints_cam, pre.R_cam_obj
        out["preceding.obj_centre_cam"] = pre.obj_centre_cam
        rec = Reconstructor(load_chord(shipped_weights("chord-gn"), shipped_weights("chord-gs")), hand)
        est = estimate_from_sample(sample, hand)
        ctx, gn, _ = rec.encode(sample["image"], sample["K"], est)
        out["gn.raw"] = gn.raw[0, :, 4::16, 4::16]
        points = est.T_cam_prior[:3, 3] + torch.empty(32, 3).uniform_(-0.08, 0.08, generator=torch.Generator().manual_seed(0)).numpy()
        out["gs.sdf"] = torch.from_numpy(rec.sdf_function(ctx)(points))
    return {k: [round(float(x), 7) for x in torch.as_tensor(v).flatten()] for k, v in out.items()}


def test_the_shipped_networks_give_the_outputs_they_were_shipped_with():
    expected = json.loads(EXPECTED.read_text())
    got = shipped_outputs()
    assert sorted(got) == sorted(expected)
    for name, values in expected.items():  # 0.1 mm, 1e-4 rad: CPUs' float kernels differ far less; any change of
        # the weights, their int8/float16 decoding, the networks or the pipeline's inputs differs far more
        torch.testing.assert_close(torch.tensor(got[name]), torch.tensor(values), atol=1e-4, rtol=0, msg=name)
    R = torch.tensor(got["preceding.R_cam_obj"]).view(3, 3)  # the preceding network's object rotation is one
    torch.testing.assert_close(R.T @ R, torch.eye(3), atol=1e-4, rtol=0)
    assert torch.linalg.det(R).item() == pytest.approx(1.0, abs=1e-4)


def test_the_shipped_preceding_network_is_stored_as_int8():
    from chord.io.torch_file import read_torch_file

    assert read_torch_file(shipped_weights("preceding"), "weights")["storage"] == "int8"


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m tests.test_shipped_weights --write  (records the shipped networks' outputs)")
    EXPECTED.write_text("{\n" + ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}" for k, v in shipped_outputs().items())
                        + "\n}\n")
    print(f"wrote {EXPECTED}")
