"""``ComicDataset``: the PyTorch dataset over chord's generated COMIC-style data.

Samples are stored already cropped around the hand (the paper's input), so a sample is
read, not resampled. See :mod:`chord.data.sample` for the returned keys and
docs/data_format.md for the files.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.data import comic_format as fmt
from chord.data.sample import subsample_sdf


class ComicDataset(torch.utils.data.Dataset):
    """Samples of one split of a chord dataset.

    Args:
        root: the dataset folder (``chord data generate --out``).
        split: ``"train"``, ``"val"`` or ``"test"`` (split by object instance).
        sdf_points: SDF samples returned per item (drawn from the instance's stored
            samples with a generator seeded by ``(seed, index)``; 0 for none).
        seed: seeds those draws (same seed, same points).
        categories: optional subset of the dataset's categories.
        instance_cache: how many instances (mesh + SDF samples) to keep in memory.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        sdf_points: int = 2048,
        seed: int = 0,
        categories: list[str] | None = None,
        instance_cache: int = 16,
    ):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: no such dataset folder")
        self.manifest = fmt.read_manifest(self.root)
        if split not in fmt.SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of {fmt.SPLITS}")
        if self.manifest.get("status") != "complete":
            raise ValueError(f"{self.root}: the dataset is incomplete; run `chord data generate` again to finish it")
        self.split = split
        self.sdf_points = sdf_points
        self.seed = seed
        wanted = set(categories) if categories else None
        instances = [i for i in self.manifest["splits"][split] if wanted is None or i.rsplit("-", 1)[0] in wanted]
        self.instance_ids = instances
        cfg = self.manifest["config"]
        sensor = cfg.get("view", {}).get("sensor")
        self.sensor = tuple(sensor) if sensor else None
        self.sample_ids = [
            fmt.sample_id(fmt.grasp_id(iid, g), v)
            for iid in instances
            for g in range(cfg["grasps"])
            for v in range(cfg["views"])
        ]
        self._cache: OrderedDict[str, dict] = OrderedDict()
        self._cache_size = instance_cache

    def __len__(self) -> int:
        return len(self.sample_ids)

    def _instance(self, iid: str) -> dict:
        if iid in self._cache:
            self._cache.move_to_end(iid)
            return self._cache[iid]
        data = fmt.read_npz(fmt.instance_path(self.root, iid), fmt.INSTANCE_ARRAYS)
        self._cache[iid] = data
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return data

    def instance_mesh(self, instance_id: str) -> trimesh.Trimesh:
        """The instance's mesh in its category's canonical frame (metres)."""
        data = self._instance(instance_id)
        return trimesh.Trimesh(data["vertices"], data["faces"], process=False)

    def __getitem__(self, index: int) -> dict:
        sid = self.sample_ids[index]
        d = fmt.read_sample(fmt.sample_path(self.root, sid), self.sensor)  # content checked: corrupt sample NAME
        f32 = lambda k: torch.from_numpy(np.ascontiguousarray(d[k], dtype=np.float32))  # noqa: E731
        chw = lambda k: torch.from_numpy(np.ascontiguousarray(d[k].transpose(2, 0, 1), dtype=np.float32))  # noqa: E731
        sample = {
            "image": torch.from_numpy(np.ascontiguousarray(d["rgb"].transpose(2, 0, 1))).float() / 255.0,
            "K": f32("K"),
            "obj_depth": f32("obj_depth"),
            "hand_depth": f32("hand_depth"),
            "obj_normal": chw("obj_normal"),
            "hand_normal": chw("hand_normal"),
            "obj_mask": torch.from_numpy(d["obj_mask"]),
            "hand_mask": torch.from_numpy(d["hand_mask"]),
            "visible": torch.from_numpy(d["visible"]),
            "hand_pose": f32("hand_pose"),
            "hand_shape": f32("hand_shape"),
            "hand_transl": f32("hand_transl"),
            "joints_cam": f32("joints_cam"),
            "hand_verts_cam": f32("hand_verts_cam"),
            "T_cam_obj": f32("T_cam_obj"),
            "category": str(d["category"]),
            "instance_id": str(d["instance_id"]),
            "grasp_id": str(d["grasp_id"]),
            "sample_id": str(d["sample_id"]),
        }
        if self.sdf_points > 0:
            inst = self._instance(sample["instance_id"])
            pts, sdf = subsample_sdf(
                inst["sdf_points"], inst["sdf"], self.sdf_points, np.random.default_rng((self.seed, index))
            )
            T = d["T_cam_obj"]
            sample["sdf_points_obj"] = torch.from_numpy(pts.astype(np.float32))
            sample["sdf_points_cam"] = torch.from_numpy((pts @ T[:3, :3].T + T[:3, 3]).astype(np.float32))
            sample["sdf"] = torch.from_numpy(sdf.astype(np.float32))
        return sample
