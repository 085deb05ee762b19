"""The image -> mesh pipeline and its commands, on a tiny trained run with hand-set decoders."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from chord.cli import main
from chord.data.comic import ComicDataset
from chord.hand import load_hand_model
from chord.recon.models import load_chord
from chord.recon.pipeline import Reconstructor, estimate_from_sample, resize_image
from chord.train.chord import train_chord
from tests.conftest import tiny_chord_experiment


@pytest.fixture(scope="module")
def tiny_run(tiny_dataset, tiny_priors, tmp_path_factory):
    """A one-epoch G_N + G_S run on the tiny dataset, with box and cylinder 'priors'."""
    run = tmp_path_factory.mktemp("chordrun") / "run"
    train_chord(tiny_dataset, run, tiny_chord_experiment(tiny_priors), progress=False)
    return run


def _set_decoder(run, out, correction: float):
    """Copy ``run`` to ``out`` with G_S's decoder replaced by the constant ``correction`` (m) to the posed prior's
    SDF (G_S has the shipped residual form): 0 gives the posed prior's surface, a correction above the prior's
    deepest inside distance gives no surface."""
    import shutil

    shutil.copytree(run, out)
    path = out / "gs" / "checkpoints" / "last.ckpt"
    ck = torch.load(path, map_location="cpu", weights_only=True)
    sd = ck["state_dict"]
    for k in [k for k in sd if k.startswith("network.decoder.")]:
        sd[k] = torch.zeros_like(sd[k])
    sd["network.decoder.l5.bias"][0] = correction / 0.1  # the decoder's output is scaled by point_scale (0.1 m)
    torch.save(ck, path)
    (out / "gs" / "checkpoints" / "best.ckpt").unlink(missing_ok=True)
    return out


def _distance_to(mesh: trimesh.Trimesh, surface: trimesh.Trimesh) -> np.ndarray:
    """(V,) signed distances (m, negative inside) of ``mesh``'s vertices to the closed ``surface``."""
    from chord.objects.sdf import MeshSDF

    return MeshSDF(surface).signed_distance(np.asarray(mesh.vertices))


def _posed_prior(models, sample) -> trimesh.Trimesh:
    return models.priors[sample["category"]].copy().apply_transform(sample["T_cam_obj"].double().numpy())


def test_resize_keeps_pixel_centres():
    image = torch.rand(3, 64, 64)
    K = torch.tensor([[100.0, 0, 30], [0, 100.0, 20], [0, 0, 1]])
    small, K2 = resize_image(image, K, 32)
    assert small.shape == (3, 32, 32) and torch.allclose(small[:, 0, 0], image[:, :2, :2].mean((1, 2)))
    assert torch.allclose(K2, torch.tensor([[50.0, 0, 15], [0, 50.0, 10], [0, 0, 1]]))
    with pytest.raises(ValueError, match="square"):
        resize_image(torch.rand(3, 20, 30), K, 10)


def test_a_zero_correction_gives_the_posed_prior_and_a_constant_one_offsets_it(tiny_run, tiny_dataset, tmp_path):
    hand = load_hand_model()
    sample = ComicDataset(tiny_dataset, "test", sdf_points=0)[0]
    est = estimate_from_sample(sample, hand)
    meshes = {}
    for correction in (0.0, 0.004):  # 4 mm: the surface moves 4 mm into the prior (its -4 mm level set)
        run = _set_decoder(tiny_run, tmp_path / f"c{correction}", correction)
        models = load_chord(run / "gn" / "checkpoints" / "last.ckpt", run / "gs" / "checkpoints" / "last.ckpt")
        assert models.gs.config.prior_residual  # the shipped form
        rec = Reconstructor(models, hand).reconstruct(sample["image"], sample["K"], est)
        assert rec.mesh is not None and rec.obj_depth.shape == (32, 32)
        assert rec.queries < 65**3 / 2  # coarse-to-fine: far fewer than the dense 64^3 grid
        meshes[correction] = (rec.mesh, _posed_prior(models, sample))
    mesh, prior = meshes[0.0]
    d = np.abs(_distance_to(mesh, prior))
    assert np.median(d) < 1e-3 and d.max() < 4e-3  # the prior's SDF grid (24^3 over 20 cm), marched on 64^3
    inner, _ = meshes[0.004]
    d = _distance_to(inner, prior)
    assert abs(np.median(d) + 0.004) < 1e-3 and (d < 0).mean() > 0.95  # inside the prior, 4 mm in
    assert torch.allclose(torch.as_tensor(est.joints_cam), sample["joints_cam"].float(), atol=1e-4)


def test_without_g_n_the_true_maps_give_the_same_sdf_and_no_maps_a_clear_error(tiny_run, tiny_dataset):
    gn_ckpt, gs_ckpt = (tiny_run / stage / "checkpoints" / "last.ckpt" for stage in ("gn", "gs"))
    hand = load_hand_model()
    sample = ComicDataset(tiny_dataset, "test", sdf_points=0)[0]
    est = estimate_from_sample(sample, hand)
    with_gn, without = Reconstructor(load_chord(gn_ckpt, gs_ckpt), hand), Reconstructor(load_chord(None, gs_ckpt), hand)
    assert without.models.gn is None and without.models.gs.config.use_appearance
    with pytest.raises(ValueError, match="no G_N, and their G_S reads object depth and normal maps"):
        without.encode(sample["image"], sample["K"], est)
    est.obj_maps = (sample["obj_depth"].numpy(), sample["obj_normal"].numpy())  # G_S reads these, not G_N's
    points = est.T_cam_prior[:3, 3] + np.random.default_rng(0).uniform(-0.1, 0.1, (200, 3))
    ctx_gn, gn_out, _ = with_gn.encode(sample["image"], sample["K"], est)
    ctx, none, _ = without.encode(sample["image"], sample["K"], est)
    assert gn_out is not None and none is None
    assert np.array_equal(with_gn.sdf_function(ctx_gn)(points), without.sdf_function(ctx)(points))


def test_reconstruct_command_writes_meshes_and_pictures(tiny_run, tiny_dataset, tmp_path, capsys):
    run = _set_decoder(tiny_run, tmp_path / "prior", 0.0)
    sample = ComicDataset(tiny_dataset, "test", sdf_points=0)[0]
    image = tmp_path / "in.png"
    Image.fromarray((sample["image"].permute(1, 2, 0).numpy() * 255).astype(np.uint8)).save(image)
    (tmp_path / "hand.json").write_text(json.dumps({k: sample[k].tolist() for k in ("hand_pose", "hand_shape", "hand_transl")}))
    (tmp_path / "obj.json").write_text(json.dumps({"T_cam_obj": sample["T_cam_obj"].tolist()}))
    K = sample["K"]
    k = f"{K[0, 0]:.6f},{K[1, 1]:.6f},{K[0, 2]:.6f},{K[1, 2]:.6f}"
    args = ["reconstruct", str(image), "--category", sample["category"], "--K", k, "--hand-json", str(tmp_path / "hand.json"),
            "--object-pose", str(tmp_path / "obj.json"), "--ckpt", str(run), "--out", str(tmp_path / "out")]
    assert main(args) == 0
    for name in ("object.ply", "object.obj", "hand.ply", "hand.obj", "overlay.png", "two_views.png"):
        assert (tmp_path / "out" / name).is_file(), name
    obj = trimesh.load(tmp_path / "out" / "object.ply")
    assert np.median(np.abs(_distance_to(obj, _posed_prior(load_chord(None, run / "gs" / "checkpoints" / "last.ckpt"),
                                                    sample)))) < 1e-3  # the posed prior, in the camera frame
    assert Image.open(tmp_path / "out" / "overlay.png").size == (64, 64)
    assert "reconstructed a" in capsys.readouterr().out
    # no surface: a clear line, exit status 1, nothing written
    empty = _set_decoder(tiny_run, tmp_path / "empty", 0.1)  # 10 cm out: beyond the priors' 3 cm inside
    args[args.index("--ckpt") + 1], args[-1] = str(empty), str(tmp_path / "none")
    assert main(args) == 1
    assert "no object surface found" in capsys.readouterr().err and not (tmp_path / "none").exists()
    # bad input: one line, status 2
    assert main(["reconstruct", str(tmp_path / "hand.json"), "--category", "box", "--ckpt", str(run), "--out",
                 str(tmp_path / "x")]) == 2
    assert "not a readable image" in capsys.readouterr().err
    assert main([*args[:3], "mug", *args[4:]]) == 2
    assert "the weights know no 'mug' (they have bottle, box)" in capsys.readouterr().err


def test_eval_chord_writes_metrics_meshes_and_a_contact_sheet(tiny_run, tiny_dataset, tmp_path, capsys):
    run = _set_decoder(tiny_run, tmp_path / "prior", 0.0)
    out = tmp_path / "eval"
    assert main(["eval", "chord", "--data", str(tiny_dataset), "--ckpt", str(run), "--out", str(out), "--no-progress",
                 "--set", "limit=2"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"]["samples"] == 2 and metrics["no_surface"] == 0
    for m in ("cd_mm2", "f5", "f10", "pd_cm", "pv_cm3"):
        assert m in metrics["model"]["overall"] and m in metrics["reference"]["overall"]
    ref_cd = metrics["reference"]["overall"]["cd_mm2"]["mean"]
    assert ref_cd > 0  # the reference is the prior at the pose, which the zero correction reconstructs
    assert metrics["model"]["overall"]["cd_mm2"]["mean"] == pytest.approx(ref_cd, rel=0.1)
    assert len(list((out / "meshes").glob("*.ply"))) == 2 and (out / "contact_sheet.png").is_file()
    assert "| overall |" in capsys.readouterr().out


def test_several_images_reconstruct_as_one_batch(tiny_run, tiny_dataset, tmp_path):
    run = _set_decoder(tiny_run, tmp_path / "prior", 0.0)
    models = load_chord(run / "gn" / "checkpoints" / "last.ckpt", run / "gs" / "checkpoints" / "last.ckpt")
    hand = load_hand_model()
    ds = ComicDataset(tiny_dataset, "test", sdf_points=0)
    samples = [ds[0], ds[len(ds) - 1]]
    ests = [estimate_from_sample(s, hand) for s in samples]
    rec = Reconstructor(models, hand)
    many = rec.reconstruct_many([s["image"] for s in samples], [s["K"] for s in samples], ests)
    for s, est, m in zip(samples, ests, many, strict=True):
        one = rec.reconstruct(s["image"], s["K"], est)
        assert m.queries == one.queries and np.allclose(m.mesh.vertices, one.mesh.vertices, atol=1e-7)


def test_a_decoderless_g_s_reconstructs_the_scaled_prior_mesh_itself(tiny_run, tiny_dataset):
    from dataclasses import replace

    from chord.models.gs import ChordSDF, GSConfig, prior_frames
    from chord.recon.models import ChordModels

    hand = load_hand_model()
    trained = load_chord(tiny_run / "gn" / "checkpoints" / "last.ckpt", tiny_run / "gs" / "checkpoints" / "last.ckpt")
    gs = ChordSDF(replace(GSConfig(), input_size=32, prior_scale=True, decoder=False, scale_width=4),
                  prior_frames(trained.priors, anchors=16, margin=1.3, grid=24))
    with torch.no_grad():  # the head answers "1.2 times longer along canonical x", whatever the image
        gs.scale_head.mlp[-1].bias[0] = float(np.arctanh(np.log(1.2) / 0.5))
    models = ChordModels(trained.gn, gs.eval(), gs.prior_meshes(), trained.image_size)
    sample = ComicDataset(tiny_dataset, "test", sdf_points=0)[0]
    rec = Reconstructor(models, hand).reconstruct(sample["image"], sample["K"], estimate_from_sample(sample, hand))
    prior = models.priors[sample["category"]]
    expected = (np.asarray(prior.vertices) * [1.2, 1.0, 1.0]) @ sample["T_cam_obj"][:3, :3].double().numpy().T \
        + sample["T_cam_obj"][:3, 3].double().numpy()
    assert rec.queries == 0 and np.array_equal(rec.mesh.faces, prior.faces)
    assert np.abs(rec.mesh.vertices - expected).max() < 1e-5
