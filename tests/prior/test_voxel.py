"""The voxel-mean prior and the prior file."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from chord.metrics.chamfer import chamfer_mm2
from chord.objects import sample_instance
from chord.objects.sdf import MeshSDF
from chord.prior import build_prior, load_prior
from chord.prior.base import PRIOR_FORMAT
from chord.prior.data import shape_set


def _shapes(meshes, category="box"):
    return shape_set(category, meshes, [np.zeros((1, 3))] * len(meshes), [np.zeros(1)] * len(meshes))


def test_prior_of_copies_of_one_shape_is_that_shape():
    box = sample_instance("box", 3).mesh
    prior = build_prior("voxel", _shapes([box] * 3), progress=False, resolution=48, surface_samples=50_000)
    other = sample_instance("box", 4).mesh
    cd_same, cd_other = chamfer_mm2(prior.mesh, box, n=10_000), chamfer_mm2(prior.mesh, other, n=10_000)
    assert cd_same < 3.0 < cd_other  # voxel 2-5 mm: the prior is the box up to marching-cubes error
    # the prior's SDF has the box's sign at points well inside / outside
    pts = np.random.default_rng(0).uniform(box.bounds[0] * 1.3, box.bounds[1] * 1.3, (500, 3))
    exact = MeshSDF(box).signed_distance(pts)
    clear = np.abs(exact) > 0.006
    assert (np.sign(prior.sdf(pts[clear])) == np.sign(exact[clear])).mean() > 0.99


def test_mean_of_two_spheres_is_the_middle_sphere():
    spheres = [trimesh.creation.icosphere(subdivisions=4, radius=r) for r in (0.04, 0.05)]
    prior = build_prior("voxel", _shapes(spheres, "bottle"), progress=False, resolution=48, truncation_voxels=8)
    radius = np.linalg.norm(prior.vertices, axis=1)
    assert radius.mean() == pytest.approx(0.045, abs=6e-4)  # mean of two SDFs: zero half-way


def test_thin_walls_of_different_radii_survive_the_aligned_mean():
    """Two open tubes (4 mm walls, radii 3 and 5 cm): as they are, the walls do not overlap and the mean has
    no wall; mapped onto the mean box first, both walls land near radius 4 cm and the mean keeps a tube."""
    tubes = [trimesh.creation.annulus(r - 0.004, r, height=0.1) for r in (0.03, 0.05)]
    wall, cavity = np.array([[0.039, 0, 0]]), np.array([[0.0, 0, 0]])
    aligned = build_prior("voxel", _shapes(tubes, "mug"), progress=False, resolution=64, surface_samples=20_000)
    assert aligned.sdf(wall)[0] < 0 < aligned.sdf(cavity)[0]
    assert np.ptp(aligned.vertices[:, 0]) == pytest.approx(0.08, abs=0.004)  # the mean size: 2 x 4 cm
    with pytest.raises(ValueError, match="no 0.0 level set"):  # as they are: no wall anywhere, no surface at all
        build_prior("voxel", _shapes(tubes, "mug"), progress=False, resolution=64, surface_samples=20_000, align="none")


def test_prior_file_round_trip_and_metadata(tmp_path):
    box = sample_instance("box", 5).mesh
    path = tmp_path / "box.prior"
    prior = build_prior("voxel", _shapes([box, box]), out=path, seed=3, progress=False, resolution=32)
    back = load_prior(path)
    assert back.method == "voxel" and back.category == "box"
    assert back.metadata["training_instances"] == ["box-00000", "box-00001"] and back.metadata["seed"] == 3
    assert back.metadata["config"]["resolution"] == 32
    pts = np.random.default_rng(1).uniform(-0.05, 0.05, (100, 3))
    assert np.allclose(back.sdf(pts), prior.sdf(pts))
    assert back.sdf_fn(torch.zeros(2, 3, requires_grad=True)).shape == (2,)


def test_two_builds_of_one_prior_share_a_fingerprint_though_their_bytes_differ(tmp_path):
    """The build time is the only thing two identical builds differ in; the fingerprint leaves it out."""
    from chord.prior.base import prior_fingerprint

    box = sample_instance("box", 5).mesh
    a, b, c = (tmp_path / f"{n}.prior" for n in "abc")
    build_prior("voxel", _shapes([box, box]), out=a, progress=False, resolution=16)
    build_prior("voxel", _shapes([box, box]), out=b, progress=False, resolution=16)
    build_prior("voxel", _shapes([box, box]), out=c, progress=False, resolution=16, seed=1)
    meta_a, meta_b = torch.load(a, weights_only=True)["metadata"], torch.load(b, weights_only=True)["metadata"]
    meta_a.pop("seconds"), meta_b.pop("seconds")
    assert meta_a == meta_b
    assert prior_fingerprint(a) == prior_fingerprint(b) != prior_fingerprint(c)  # the seed is in the metadata


def test_unknown_or_newer_versions_and_bad_files_are_refused(tmp_path):
    box = sample_instance("box", 5).mesh
    path = tmp_path / "box.prior"
    build_prior("voxel", _shapes([box]), out=path, progress=False, resolution=24)
    data = torch.load(path, weights_only=True)
    for version, message in ((2, "version 2 is unknown or newer"), ("1", "version '1' is unknown")):
        data["version"] = version
        torch.save(data, tmp_path / "v.prior")
        with pytest.raises(ValueError, match=message):
            load_prior(tmp_path / "v.prior")
    torch.save({"format": "something"}, tmp_path / "f.prior")
    with pytest.raises(ValueError, match="not a chord prior file"):
        load_prior(tmp_path / "f.prior")
    (tmp_path / "junk.prior").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.prior: not a readable chord prior file"):
        load_prior(tmp_path / "junk.prior")
    with pytest.raises(FileNotFoundError, match="no such prior file"):
        load_prior(tmp_path / "none.prior")
    assert PRIOR_FORMAT == "chord-prior"
