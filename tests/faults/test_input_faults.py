"""Inputs: one validation layer (chord.io.validate) refuses bad intrinsics, poses, images and settings in one
line naming the input, before any result is written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from chord.data import comic_format as fmt

from .conftest import one_error, run


@pytest.fixture
def scene(fault_dataset, tmp_path):
    """A sample of the fault dataset as a reconstruct command's inputs: image, K text, hand and pose files."""
    d = fmt.read_sample(fmt.sample_path(fault_dataset, "box-00001-g00-v00"))
    Image.fromarray(d["rgb"]).save(tmp_path / "image.png")
    (tmp_path / "hand.json").write_text(json.dumps({k: d[k].tolist() for k in ("hand_pose", "hand_shape",
                                                                                "hand_transl")}))
    (tmp_path / "pose.json").write_text(json.dumps({"T_cam_obj": d["T_cam_obj"].tolist()}))
    K = d["K"]
    return {"image": tmp_path / "image.png", "K": f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}", "d": d,
            "args": ["reconstruct", tmp_path / "image.png", "--category", "box", "--hand-json", tmp_path / "hand.json",
                     "--object-pose", tmp_path / "pose.json", "--out", tmp_path / "out"]}


@pytest.mark.parametrize("K, message", [
    ("nan,500,16,16", "--K: Intrinsics: 1 of 9 values are NaN or inf"),
    ("inf,inf,16,16", "NaN or inf"),
    ("1e12,1e12,16,16", "is beyond"),
    ("500,500,-1e6,1e6", "principal point (-1e+06, 1e+06) is not within"),
    ("0,500,16,16", "the focal lengths must be positive"),
])
def test_bad_intrinsics_are_one_line_before_any_work(scene, tmp_path, capsys, K, message):
    code, _, err = run([*scene["args"], "--K", K, "--category", "Box"], capsys)  # Box: normalised, not refused
    assert code == 2
    one_error(err, message)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("pose, message", [
    (np.zeros((4, 4)), "not a rigid transform"),
    (np.diag([1.0, 1.0, 1.0, 1.0]) * [[2], [1], [1], [1]] + np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.5],
                                                                       [0, 0, 0, 0]]), "not a proper rotation"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -0.5], [0, 0, 0, 1.0]]), "not in front of the camera"),
], ids=["all zero", "scaled", "behind the camera"])
def test_nonsense_object_poses_are_refused_naming_the_pose(scene, tmp_path, capsys, pose, message):
    (tmp_path / "pose.json").write_text(json.dumps({"T_cam_obj": pose.tolist()}))
    code, _, err = run([*scene["args"], "--K", scene["K"]], capsys)
    assert code == 2
    one_error(err, "object pose", message)
    assert not (tmp_path / "out").exists()


def test_a_nan_hand_is_refused_as_such_not_as_no_surface(scene, tmp_path, capsys):
    hand = json.loads((tmp_path / "hand.json").read_text())
    hand["hand_pose"][3][1] = float("nan")
    (tmp_path / "hand.json").write_text(json.dumps(hand))
    code, _, err = run([*scene["args"], "--K", scene["K"]], capsys)
    assert code == 2
    one_error(err, "hand estimate hand_pose: 1 of 48 values are NaN or inf")
    assert "no object surface" not in err


def test_16_bit_images_are_scaled_not_clipped(tmp_path):
    from chord.io.validate import read_image

    grey = (np.arange(64 * 48, dtype=np.uint32).reshape(48, 64) * 20).astype(np.uint16)
    Image.fromarray(grey).save(tmp_path / "g16.png")
    assert Image.open(tmp_path / "g16.png").mode.startswith("I")
    rgb = read_image(tmp_path / "g16.png")
    assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8
    assert np.abs(rgb[..., 0].astype(int) - np.round(grey / 65535 * 255)).max() <= 1  # not all white
    Image.fromarray(np.zeros((4, 4), np.float32)).save(tmp_path / "f.tiff")
    with pytest.raises(ValueError, match="floating-point"):
        read_image(tmp_path / "f.tiff")


def test_an_image_over_the_size_limit_is_one_line(scene, tmp_path, capsys):
    Image.new("1", (9000, 8000)).save(tmp_path / "huge.png")  # 72 MP, a few kB on disk
    args = list(scene["args"])
    args[1] = tmp_path / "huge.png"
    code, _, err = run(args, capsys)
    assert code == 2
    one_error(err, "huge.png: 9000x8000 px is over the limit of 64,000,000 pixels")


def test_settings_have_upper_bounds_and_no_interpolations(scene, tmp_path, capsys, monkeypatch):
    code, _, err = run([*scene["args"], "--set", "coarse=4000"], capsys)
    assert code == 2
    one_error(err, "coarse: must be <= 256, got 4000")
    monkeypatch.setenv("CHORD_FAULT_SECRET", "hunter2")
    (tmp_path / "c.yaml").write_text("coarse: ${oc.env:CHORD_FAULT_SECRET}\n")
    code, _, err = run([*scene["args"], "--config", tmp_path / "c.yaml"], capsys)
    assert code == 2
    one_error(err, "coarse: interpolations (${...}) are not allowed")
    assert "hunter2" not in err
    code, _, err = run([*scene["args"], "--set", "margin=nan"], capsys)
    assert code == 2
    one_error(err, "margin: must be a finite number")


@pytest.mark.parametrize("flags, message", [
    (["--res", "100000"], "res: must be <= 2048, got 100000"),
    (["--views", "1000000"], "views: must be <= 10000, got 1000000"),
    (["--set", "grasp_tries=1000"], "grasp_tries: must be <= 100, got 1000"),
    (["--set", "view.max_tries=99999"], "view.max_tries: must be <= 10000, got 99999"),
])
def test_dataset_sizes_have_upper_bounds_before_anything_is_written(tmp_path, capsys, flags, message):
    out = tmp_path / "data"
    code, _, err = run(["data", "generate", "--out", out, *flags], capsys)
    assert code == 2
    one_error(err, message)
    assert not out.exists()


def test_the_app_refuses_bad_uploads_in_its_status_line(tmp_path, monkeypatch):
    pytest.importorskip("gradio")
    from chord import app
    from chord.recon.camera import parse_intrinsics

    with pytest.raises(ValueError, match="NaN or inf"):
        parse_intrinsics("nan,1,2,3", 64, 64)
    monkeypatch.setattr(app, "MAX_UPLOAD_BYTES", 1000)
    big = tmp_path / "big.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(big)
    with pytest.raises(ValueError, match="over the limit of"):
        app.read_upload({"path": str(big)})


def test_a_corrupt_hand_landmarker_bundle_is_one_line(scene, tmp_path, capsys):
    pytest.importorskip("mediapipe")
    bad = tmp_path / "bad.task"
    bad.write_bytes(b"PK\x03\x04 not really a bundle" * 100)
    args = [a for a in scene["args"] if a not in ("--hand-json", tmp_path / "hand.json")]
    code, _, err = run([*args, "--landmarker", bad], capsys)
    assert code == 2
    one_error(err, f"{bad}: not a usable hand landmarker bundle")


def test_environment_variables_are_checked_like_flags(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CHORD_HAND_MODEL", "xyz")
    code, _, err = run(["hand", "export", "--out", tmp_path / "h.obj"], capsys)
    assert code == 2
    one_error(err, "$CHORD_HAND_MODEL: must be one of open, mano, got 'xyz'")
    monkeypatch.setenv("CHORD_HAND_MODEL", "MANO")  # the backend named in capitals is the backend, not the open hand
    monkeypatch.delenv("CHORD_MANO_PATH", raising=False)
    code, _, err = run(["hand", "export", "--out", tmp_path / "h.obj"], capsys)
    assert code == 2
    one_error(err, "--hand mano needs --mano-path")
    assert not (tmp_path / "h.obj").exists()


def test_chord_debug_shows_the_traceback_too(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CHORD_MANO_PATH", raising=False)
    args = ["hand", "export", "--hand", "mano", "--out", tmp_path / "h.obj"]
    code, _, err = run(args, capsys)
    assert code == 2 and "Traceback" not in err
    monkeypatch.setenv("CHORD_DEBUG", "1")
    code, _, err = run(args, capsys)
    assert code == 2 and "Traceback (most recent call last)" in err and "load_hand_backend" in err
    assert err.rstrip().splitlines()[-1].startswith("chord: error: --hand mano needs --mano-path")
