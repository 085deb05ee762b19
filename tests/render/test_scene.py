"""The surroundings: a table below everything, walls behind facing the camera, clutter that keeps clear."""

import numpy as np

from chord.render.scene import sample_surroundings


def _setup(seed):
    rng = np.random.default_rng(seed)
    up = np.array([0.0, -1.0, 0.0]) + rng.normal(0, 0.2, 3)
    up /= np.linalg.norm(up)
    target = np.array([0.0, 0.0, 0.5]) + rng.normal(0, 0.02, 3)
    keep = target + rng.normal(0, 0.04, (300, 3))
    return rng, up, target, keep


def test_table_lies_below_everything_and_walls_behind():
    tables = walls = 0
    for seed in range(30):
        rng, up, target, keep = _setup(seed)
        items = sample_surroundings(rng, up, target, keep)
        for it in items:
            if it.kind == "table":
                tables += 1
                assert (it.vertices @ up).max() < (keep @ up).min() + 1e-9
            if it.kind == "wall":
                walls += 1
                centre = it.vertices.mean(0)
                assert centre @ target / np.linalg.norm(target) > np.linalg.norm(target)  # behind the target
    assert tables > 15 and walls >= 30


def test_distractors_keep_clear_and_rest_on_the_table():
    for seed in range(30):
        rng, up, target, keep = _setup(seed)
        items = sample_surroundings(rng, up, target, keep, occluder_prob=0.0)
        table = [it for it in items if it.kind == "table"]
        for it in items:
            if it.kind != "distractor":
                continue
            d = np.linalg.norm(keep[:, None] - it.vertices[None], axis=2).min()
            assert d > 0.005
            assert np.isclose((it.vertices @ up).min(), (table[0].vertices @ up).mean(), atol=1e-6)


def test_surroundings_are_seeded():
    a = sample_surroundings(*_setup(3))
    b = sample_surroundings(*_setup(3))
    assert [x.kind for x in a] == [x.kind for x in b]
    assert all(np.array_equal(x.vertices, y.vertices) for x, y in zip(a, b, strict=True))
