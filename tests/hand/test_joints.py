import torch

from chord.hand import joints as J


def test_permutations_round_trip():
    x = torch.randn(4, 21, 3)
    torch.testing.assert_close(J.openpose_to_mano_tips(J.mano_tips_to_openpose(x)), x)
    torch.testing.assert_close(J.mano_tips_to_openpose(J.openpose_to_mano_tips(x)), x)
    assert sorted(J.MANO_TIPS_TO_OPENPOSE) == list(range(21))


def test_permutation_agrees_with_names():
    alias = {"index1": "index_mcp", "index2": "index_pip", "index3": "index_dip",
             "middle1": "middle_mcp", "middle2": "middle_pip", "middle3": "middle_dip",
             "ring1": "ring_mcp", "ring2": "ring_pip", "ring3": "ring_dip",
             "pinky1": "pinky_mcp", "pinky2": "pinky_pip", "pinky3": "pinky_dip",
             "thumb1": "thumb_cmc", "thumb2": "thumb_mcp", "thumb3": "thumb_ip"}
    for i, name in enumerate(J.OPENPOSE_NAMES):
        mano_name = J.MANO_TIPS_NAMES[J.MANO_TIPS_TO_OPENPOSE[i]]
        assert alias.get(mano_name, mano_name) == name


def test_trees_are_consistent():
    # each OpenPose bone maps to a MANO bone (or a joint -> tip bone)
    for i, p in enumerate(J.OPENPOSE_PARENTS):
        if p < 0:
            continue
        child_mt, parent_mt = J.MANO_TIPS_TO_OPENPOSE[i], J.MANO_TIPS_TO_OPENPOSE[p]
        if child_mt < 16:
            assert J.MANO_PARENTS[child_mt] == parent_mt
        else:
            assert J.MANO_CHILD_KEYPOINT[parent_mt] == child_mt
