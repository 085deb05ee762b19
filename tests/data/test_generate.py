"""The generator: splits, determinism, resume after a kill, refusing a different config."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from chord.config import ConfigError, from_dict, to_dict
from chord.data import comic_format as fmt
from chord.data.check import check_dataset
from chord.data.generate import (
    GenerateConfig,
    config_of_manifest,
    derive_seed,
    draw_hand_shape,
    expected_files,
    generate,
    make_splits,
)


def _arrays(root: Path, rel: str) -> dict:
    return fmt.read_npz(root / rel)


def test_splits_are_disjoint_by_instance_and_cover_every_instance(tiny_config):
    splits = make_splits(tiny_config)
    sets = {k: set(v) for k, v in splits.items()}
    assert not (sets["train"] & sets["val"]) and not (sets["train"] & sets["test"]) and not (sets["val"] & sets["test"])
    all_ids = {fmt.instance_id(c, i) for c in tiny_config.categories for i in range(3)}
    assert sets["train"] | sets["val"] | sets["test"] == all_ids
    for cat in tiny_config.categories:  # 3 instances: one per split
        assert [sum(i.startswith(cat) for i in splits[s]) for s in fmt.SPLITS] == [1, 1, 1]
    bigger = make_splits(GenerateConfig(categories=("mug",), instances=20))
    assert [len(bigger[s]) for s in fmt.SPLITS] == [16, 2, 2]


def test_seeds_are_independent_of_other_categories():
    a = make_splits(GenerateConfig(categories=("mug",), instances=10, seed=3))
    b = make_splits(GenerateConfig(categories=("box", "mug"), instances=10, seed=3))
    assert a["test"] == [i for i in b["test"] if i.startswith("mug")]
    assert derive_seed(1, 2, 3) == derive_seed(1, 2, 3) != derive_seed(1, 2, 4)


def test_generated_dataset_checks_clean(tiny_dataset, tiny_config):
    report = check_dataset(tiny_dataset)
    assert report.ok, report.problems
    assert report.counts["samples"] == 12 and report.counts["instances"] == 6
    manifest = fmt.read_manifest(tiny_dataset)
    assert manifest["status"] == "complete" and manifest["config"] == to_dict(tiny_config)
    # the manifest records the grasp settings' values, not a preset name
    assert manifest["config"]["grasp"]["close_iters"] == tiny_config.grasp.close_iters == 30
    assert config_of_manifest(manifest) == tiny_config
    sums = (tiny_dataset / "SHA256SUMS").read_text().splitlines()
    assert len(sums) == 6 + 6 + 12


def test_resume_after_kill_gives_the_same_arrays(tiny_dataset, tiny_config, tmp_path):
    """Kill a 2-worker CLI run mid-way, resume it with 2 workers, and compare with the 1-worker fixture."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "chord.cli", "data", "generate", "--out", str(out), "--categories", "box,bottle",
           "--instances", "3", "--grasps", "1", "--views", "2", "--res", "64", "--sdf-points", "1000",
           "--preset", "fast", "--seed", "5", "--workers", "2", "--no-progress", "--set", "grasp_tries=1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "samples").glob("*.npz"))) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_before = len(list((out / "samples").glob("*.npz")))
    assert 3 <= n_before < 12, "the run should have been killed part-way"
    assert fmt.read_manifest(out)["status"] == "in progress"
    (out / "samples" / ".mug-00000-g00-v00.npz.tmpXYZ.npz").write_bytes(b"half a file")  # a torn write
    lines = []
    generate(out, tiny_config, workers=2, progress=False, log=lines.append)
    assert "resuming" in lines[0]
    assert not [p for p in (out / "samples").iterdir() if p.name.startswith(".")]
    assert check_dataset(out).ok
    files = expected_files(tiny_config)
    for rel in files["samples"] + files["instances"] + files["grasps"]:
        a, b = _arrays(tiny_dataset, rel), _arrays(out, rel)
        assert a.keys() == b.keys()
        for k in a:
            assert np.array_equal(a[k], b[k]), f"{rel}:{k} differs"


def test_a_different_config_in_the_same_folder_is_refused(tiny_dataset, tiny_config):
    other = replace(tiny_config, views=3, view=replace(tiny_config.view, max_tries=7))
    with pytest.raises(ValueError, match=r"different config \(view.max_tries: 30 -> 7; views: 2 -> 3\)"):
        generate(tiny_dataset, other, progress=False, log=lambda *_: None)
    with pytest.raises(ValueError, match=r"grasp.close_iters: 30 -> 120"):
        generate(tiny_dataset, replace(tiny_config, grasp=GenerateConfig().grasp), progress=False, log=lambda *_: None)


def test_config_validation():
    with pytest.raises(ValueError, match="categories: unknown category 'teapot'"):
        GenerateConfig(categories=("teapot",))
    with pytest.raises(ConfigError, match="^views: must be >= 1, got 0$"):
        GenerateConfig(views=0)
    with pytest.raises(ConfigError, match="^split_fractions: must sum to 1"):
        GenerateConfig(split_fractions=(0.5, 0.1, 0.1))
    with pytest.raises(ConfigError, match="^hand_shape_clip: must be >= 0"):
        GenerateConfig(hand_shape_clip=-1)
    cfg = GenerateConfig(categories=("Trigger-Sprayer",))
    assert cfg.categories == ("trigger_sprayer",)
    assert from_dict(GenerateConfig, to_dict(cfg)) == cfg


def test_version_1_manifests_read_as_the_mean_hand_and_the_named_grasp_settings():
    v1 = {"version": 1, "config": {**{k: v for k, v in to_dict(GenerateConfig()).items()
                                      if k not in ("grasp", "hand_shape_clip")}, "grasp_preset": "fast"}}
    cfg = config_of_manifest(v1)
    assert cfg.hand_shape_clip == 0 and cfg.grasp.close_iters == 30 and cfg.grasp.settle_iters == 5


def test_hand_shapes_are_drawn_per_grasp_standard_normal_and_clipped():
    cfg = GenerateConfig(categories=("mug",), instances=400, grasps=5, hand_shape_clip=2.5)
    shapes = np.stack([draw_hand_shape(cfg, "mug", i, g) for i in range(400) for g in range(5)])
    assert shapes.shape == (2000, 10)
    assert np.abs(shapes).max() <= 2.5 and (np.abs(shapes) == 2.5).any()  # clipped, not truncated
    np.testing.assert_allclose(shapes.std(0), 0.99, atol=0.05)  # SD of N(0,1) clipped at 2.5: 0.986
    np.testing.assert_allclose(shapes.mean(0), 0.0, atol=0.07)
    assert np.array_equal(draw_hand_shape(cfg, "mug", 3, 1), draw_hand_shape(cfg, "mug", 3, 1))
    assert not np.array_equal(draw_hand_shape(cfg, "mug", 3, 1), draw_hand_shape(cfg, "mug", 3, 2))
    assert not draw_hand_shape(replace(cfg, hand_shape_clip=0), "mug", 3, 1).any()


def test_grasps_use_their_drawn_hand_shape(tiny_dataset, tiny_config):
    files = expected_files(tiny_config)
    stored = np.stack([_arrays(tiny_dataset, rel)["shape"] for rel in files["grasps"]])
    assert stored.std(0).min() > 0.2  # no longer one hand for every grasp
    for rel in files["grasps"]:
        iid, g = Path(rel).stem.rsplit("-g", 1)
        cat, index = iid.rsplit("-", 1)
        np.testing.assert_allclose(_arrays(tiny_dataset, rel)["shape"],
                                   draw_hand_shape(tiny_config, cat, int(index), int(g)), atol=1e-6)
    for rel in files["samples"]:  # and every view stores its grasp's shape
        sid = Path(rel).stem
        grasp = _arrays(tiny_dataset, f"grasps/{sid.rsplit('-v', 1)[0]}.npz")
        np.testing.assert_allclose(_arrays(tiny_dataset, rel)["hand_shape"], grasp["shape"], atol=1e-6)


def test_check_finds_corrupt_missing_and_changed_files(tiny_dataset, tmp_path):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(tiny_dataset, root)
    samples = sorted((root / "samples").glob("*.npz"))
    samples[0].write_bytes(b"not an npz")
    samples[1].unlink()
    data = dict(np.load(samples[2]))
    data["obj_mask"] = ~data["obj_mask"]
    np.savez_compressed(samples[2], **data)
    problems = check_dataset(root).problems
    text = "\n".join(problems)
    assert f"corrupt sample {samples[0].stem} ({samples[0]}: not a readable npz" in text
    assert f"{samples[1]}: missing file" in text
    assert f"{samples[2]}: obj_mask disagrees with obj_depth > 0" in text
    assert f"{samples[2]}: checksum mismatch" in text


def test_blender_renderer_needs_its_python_and_makes_a_valid_dataset(tiny_config, tmp_path, monkeypatch, bpy_python):
    cfg = replace(tiny_config, categories=("box",), instances=1, grasps=1, views=1, res=48, renderer="blender",
                  blender_samples=4)
    monkeypatch.setenv("CHORD_BLENDER_PYTHON", str(tmp_path / "no-python"))
    with pytest.raises(FileNotFoundError, match="setup_blender.sh"):
        generate(tmp_path / "refused", cfg, progress=False, log=lambda *_: None)
    assert not (tmp_path / "refused").exists()  # refused before anything was written
    monkeypatch.setenv("CHORD_BLENDER_PYTHON", str(bpy_python))
    generate(tmp_path / "cycles", cfg, progress=False, log=lambda *_: None)
    assert check_dataset(tmp_path / "cycles").ok
    (path,) = (tmp_path / "cycles" / "samples").glob("*.npz")
    d = fmt.read_npz(path)
    rgb = d["rgb"].astype(float)
    # the object and hand pixels differ from the background the look put behind them
    assert rgb.std() > 5 and d["visible"].any()


def test_pool_workers_start_with_ctrl_c_ignored_and_the_parent_handler_comes_back(monkeypatch):
    """The generator's pool is created while the parent ignores SIGINT (spawned workers inherit the ignored
    signal, so a Ctrl-C while they start prints no traceback of theirs); the parent's handler is back after."""
    import multiprocessing as mp
    import signal

    from chord.data import generate as G

    seen = {}

    class FakeContext:
        def Pool(self, workers, initializer=None):  # noqa: N802 (multiprocessing's name)
            seen["handler"], seen["workers"], seen["init"] = signal.getsignal(signal.SIGINT), workers, initializer
            return "pool"

    monkeypatch.setattr(mp, "get_context", lambda kind: FakeContext() if kind == "spawn" else None)

    def mine(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, mine)
    try:
        assert G._spawn_ignoring_sigint(3) == "pool"
        assert seen == {"handler": signal.SIG_IGN, "workers": 3, "init": G._worker_init}
        assert signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, previous)


def _ignore_sigterm(ready_dir):
    import os
    import signal
    from pathlib import Path

    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    (Path(ready_dir) / str(os.getpid())).touch()


def _sleep(seconds):
    import time

    time.sleep(seconds)
    return seconds


def test_an_interrupted_pool_kills_the_workers_a_sigterm_cannot_stop(monkeypatch, tmp_path):
    """_stop_workers gives SIGTERM its grace period, then kills what is left, and returns."""
    import multiprocessing as mp
    import time

    from chord.data import generate as G

    monkeypatch.setattr(G, "STOP_GRACE_SECONDS", 1.0)
    pool = mp.get_context("spawn").Pool(2, initializer=_ignore_sigterm, initargs=(str(tmp_path),))
    pool.map_async(_sleep, [30, 30])
    deadline = time.monotonic() + 120
    while len(list(tmp_path.iterdir())) < 2:  # both workers started, deaf to SIGTERM
        assert time.monotonic() < deadline
        time.sleep(0.05)
    workers = list(pool._pool)
    start = time.monotonic()
    G._stop_workers(pool)
    assert time.monotonic() - start < 10
    assert [p.exitcode for p in workers] == [-9, -9]


def test_a_view_that_needs_more_draws_gets_them_and_views_found_early_are_unchanged(tiny_dataset, tiny_config,
                                                                                      monkeypatch):
    import chord.data.generate as gen

    inst = gen.build_instance(tiny_config, "box", 0)
    grasp = gen.make_grasps(tiny_dataset, tiny_config, "box", 0, [0], instance=inst)[0]
    scene = gen.GraspScene(tiny_config, inst.mesh.vertices.astype(np.float64), inst.mesh.faces.astype(np.int64), grasp,
                           arm_seed=gen.arm_seed(tiny_config, "box", 0, 0))
    stored = fmt.read_npz(fmt.sample_path(tiny_dataset, "box-00000-g00-v00"))
    again, _ = gen.render_view(tiny_config, scene, "box", 0, 0, 0)
    assert np.array_equal(again["rgb"], stored["rgb"])  # found within max_tries: the same view as ever

    real, calls = gen.visibility_ok, []

    def refuse_first(n):
        def rule(obj_mask, hand_mask, visible, settings, *rest):
            calls.append(settings.photo_min_hand_visible)
            return len(calls) > n and real(obj_mask, hand_mask, visible, settings, *rest)
        return rule

    n = tiny_config.view.max_tries
    monkeypatch.setattr(gen, "visibility_ok", refuse_first(n + 2))
    arrays, strings = gen.render_view(tiny_config, scene, "box", 0, 0, 0)  # past max_tries: drawing went on
    assert strings["sample_id"] == "box-00000-g00-v00" and len(calls) > n
    strict = tiny_config.view.photo_min_hand_visible
    assert set(calls[:n]) == {strict} and set(calls[n:]) == {strict - gen.RESCUE_HAND_VISIBLE}  # then the rescue rule
    monkeypatch.setattr(gen, "visibility_ok", lambda *a, **k: False)
    rescue = rf"in {8 * tiny_config.view.max_tries} tries \(8 x view.max_tries, the last under the rescue rule"
    with pytest.raises(RuntimeError, match=rescue):
        gen.render_view(tiny_config, scene, "box", 0, 0, 0)
