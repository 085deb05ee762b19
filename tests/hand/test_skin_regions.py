"""Skin regions: palms on the palmar side, nails on the backs of the fingertips, and their tints."""

import numpy as np
import torch

from chord.hand import load_hand_model
from chord.hand.skin_regions import skin_regions, skin_tint


def _rest(hand):
    out = hand.articulate(torch.zeros(1, 16, 3))
    return out.vertices[0].numpy()


def test_regions_lie_where_hands_have_them():
    hand = load_hand_model("open")
    r = skin_regions(hand)
    v = _rest(hand)
    assert all(a.shape == (len(v),) and a.min() >= 0 and a.max() <= 1 for a in (r.palm, r.nail, r.crease, r.tip))
    palm, nail = r.palm > 0.5, r.nail > 0.5
    assert 0.2 < palm.mean() < 0.5 and 0.02 < nail.mean() < 0.15
    # nails and palms do not overlap; fingertip nails sit at the distal end (towards -x), on the back (+y)
    assert not (palm & nail).any()
    fingers = nail & (v[:, 2] < 0.01)  # the four fingers (the thumb is at +z)
    assert v[fingers, 0].mean() < v[:, 0].mean() - 0.03
    wrist_y = v[:, 1].mean()
    assert (v[fingers, 1] > wrist_y).mean() > 0.9


def test_tints_lighten_palms_more_on_darker_skin_and_whiten_nails():
    hand = load_hand_model("open")
    r = skin_regions(hand)
    light, dark = np.array([0.6, 0.4, 0.3]), np.array([0.06, 0.035, 0.025])
    t_light = skin_tint(r, light, np.random.default_rng(0))
    t_dark = skin_tint(r, dark, np.random.default_rng(0))
    assert t_light.shape == (len(r.palm), 3)
    back = (r.palm == 0) & (r.nail == 0) & (r.tip == 0) & (r.crease == 0)
    assert np.allclose(t_light[back], 1.0)
    pal = r.palm > 0.9
    assert t_dark[pal].mean() > t_light[pal].mean() > 1.05
    nails = r.nail > 0.9
    assert (dark * t_dark[nails]).mean() > 5 * dark.mean()  # pale nails on dark skin
