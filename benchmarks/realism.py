"""Realism of a dataset's renders, judged by a detector none of chord's code trained.

Usage: .venv/bin/python benchmarks/realism.py DATA [DATA ...] [-n 120] [--split all]
       [--sheet realism.png] [--json realism.json]

For each dataset folder (``chord data generate`` output), MediaPipe's hand landmarker (the
photo path's detector, ``chord setup landmarker``; trained on real photos) is run on ``n``
samples' RGB images (drawn evenly over the dataset, the same ones on every run), with
MediaPipe's default confidences (0.5) and one hand. Reported per dataset:

- ``detection_rate``: the fraction of images in which it finds a hand;
- ``error_px`` (mean, median): where found, the mean distance in pixels of the stored
  resolution between its 21 landmarks and the true keypoints (``joints_cam`` projected by
  ``K``), the same OpenPose order on both sides;
- ``right_rate``: where found, the fraction labelled a right hand (chord's hands are right), and
  ``error_px_right``: the mean error of those alone (a hand taken for a left one is fitted
  mirrored, thumb for little finger, and is far off);
- ``error_px_mapped`` (mean, median): the same error after MediaPipe's landmarks are moved onto
  chord's keypoint definitions (``chord.recon.landmarks.to_chord_keypoints``: MANO's wrist joint
  is the centre of the wrist, MediaPipe's wrist landmark a fifth of the palm further towards the
  fingers; the photo path applies the same map). Its offsets are calibrated on training-split
  renders (``--calibrate``); measure on another split;
- per category, the detection rate and the mean error.

``--calibrate OUT.json`` fits those offsets (the per-keypoint median over right-labelled
detections, :func:`chord.recon.landmarks.calibrate_offsets`) on the images measured, writes them
and prints them as the array to paste into ``MEDIAPIPE_OFFSETS``.

``--sheet`` draws a contact sheet: each image with the true keypoints (green) and MediaPipe's
(red, or a red frame where none was found), so the figures can be checked by eye.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from chord.data import comic_format as fmt


@dataclass
class ImageResult:
    sample_id: str
    category: str
    found: bool
    error_px: float | None = None
    right: bool | None = None
    score: float | None = None
    error_px_mapped: float | None = None
    detected_uv: list | None = field(default=None, repr=False)
    true_uv: list | None = field(default=None, repr=False)


@dataclass
class RealismReport:
    """The detector's figures on one dataset (see the module docstring)."""

    data: str
    images: int
    detection_rate: float
    error_px_mean: float | None
    error_px_median: float | None
    right_rate: float | None
    error_px_right: float | None = None
    error_px_mapped_mean: float | None = None
    error_px_mapped_median: float | None = None
    per_category: dict = field(default_factory=dict)
    results: list[ImageResult] = field(default_factory=list)

    def summary(self) -> dict:
        d = asdict(self)
        d.pop("results")
        return d


def pick_samples(root: Path, n: int, split: str = "all") -> list[str]:
    """``n`` sample ids spread evenly over the dataset's sorted samples (of one split, or all)."""
    manifest = fmt.read_manifest(root)
    ids = sorted(p.stem for p in (root / "samples").glob("*.npz"))
    if split != "all":
        keep = set(manifest["splits"][split])
        ids = [s for s in ids if s.rsplit("-g", 1)[0] in keep]
    if not ids:
        raise ValueError(f"{root}: no samples{'' if split == 'all' else ' in split ' + split}")
    if n >= len(ids):
        return ids
    return [ids[int(i)] for i in np.linspace(0, len(ids) - 1, n).round().astype(int)]


def project(joints_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(21,2) pixel coordinates of (21,3) camera-frame points."""
    p = joints_cam @ K.T
    return p[:, :2] / p[:, 2:3]


def measure(root: str | Path, n: int = 120, split: str = "all", landmarker=None) -> RealismReport:
    """Run the hand landmarker on ``n`` samples of the dataset at ``root``."""
    from chord.recon.landmarks import HandLandmarker, to_chord_keypoints

    root = Path(root)
    own = landmarker is None
    landmarker = landmarker or HandLandmarker(max_hands=1, min_confidence=0.5)
    results = []
    try:
        for sid in pick_samples(root, n, split):
            z = fmt.read_npz(fmt.sample_path(root, sid), ("rgb", "joints_cam", "K"))
            category = sid.split("-", 1)[0]
            hands = landmarker.detect(z["rgb"])
            if not hands:
                results.append(ImageResult(sid, category, False))
                continue
            h = hands[0]
            true_uv = project(z["joints_cam"], z["K"])
            err = float(np.linalg.norm(h.uv - true_uv, axis=1).mean())
            mapped = float(np.linalg.norm(to_chord_keypoints(h.uv, h.right) - true_uv, axis=1).mean())
            results.append(ImageResult(sid, category, True, err, h.right, h.score, mapped,
                                       h.uv.round(2).tolist(), true_uv.round(2).tolist()))
    finally:
        if own:
            landmarker.close()
    return report_of(str(root), results)


def report_of(name: str, results: list[ImageResult]) -> RealismReport:
    found = [r for r in results if r.found]
    errs = np.array([r.error_px for r in found])
    mapped = np.array([r.error_px_mapped for r in found if r.error_px_mapped is not None])
    per_cat = {}
    for cat in sorted({r.category for r in results}):
        rs = [r for r in results if r.category == cat]
        fs = [r.error_px for r in rs if r.found]
        per_cat[cat] = {"images": len(rs), "detection_rate": round(len(fs) / len(rs), 3),
                        "error_px_mean": round(float(np.mean(fs)), 2) if fs else None}
    return RealismReport(
        data=name, images=len(results), detection_rate=round(len(found) / max(len(results), 1), 3),
        error_px_mean=round(float(errs.mean()), 2) if len(found) else None,
        error_px_median=round(float(np.median(errs)), 2) if len(found) else None,
        right_rate=round(float(np.mean([r.right for r in found])), 3) if found else None,
        error_px_right=round(float(np.mean([r.error_px for r in found if r.right])), 2) if any(r.right for r in found) else None,
        error_px_mapped_mean=round(float(mapped.mean()), 2) if len(mapped) else None,
        error_px_mapped_median=round(float(np.median(mapped)), 2) if len(mapped) else None,
        per_category=per_cat, results=results,
    )


def contact_sheet(roots: list[Path], per_row: int, out: Path, landmarker) -> None:
    """Images of each dataset (one block of rows per dataset) with true (green) and detected (red) keypoints."""
    from PIL import Image, ImageDraw

    tiles = []
    for root in roots:
        for sid in pick_samples(root, per_row):
            z = fmt.read_npz(fmt.sample_path(root, sid), ("rgb", "joints_cam", "K"))
            img = Image.fromarray(z["rgb"])
            draw = ImageDraw.Draw(img)
            for u, v in project(z["joints_cam"], z["K"]):
                draw.ellipse([u - 2, v - 2, u + 2, v + 2], fill=(0, 255, 0))
            hands = landmarker.detect(z["rgb"])
            if hands:
                for u, v in hands[0].uv:
                    draw.ellipse([u - 2, v - 2, u + 2, v + 2], fill=(255, 0, 0))
            else:
                draw.rectangle([0, 0, img.width - 1, img.height - 1], outline=(255, 0, 0), width=4)
            tiles.append(img)
    w, h = tiles[0].size
    rows = -(-len(tiles) // per_row)
    sheet = Image.new("RGB", (per_row * w, rows * h), (255, 255, 255))
    for i, t in enumerate(tiles):
        sheet.paste(t, ((i % per_row) * w, (i // per_row) * h))
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", nargs="+", type=Path, help="dataset folders (chord data generate output)")
    ap.add_argument("-n", type=int, default=120, help="images per dataset, spread evenly (default: 120)")
    ap.add_argument("--split", default="all", choices=("all", *fmt.SPLITS), help="which split's samples (default: all)")
    ap.add_argument("--sheet", type=Path, help="write a contact sheet PNG (8 images per dataset)")
    ap.add_argument("--json", type=Path, help="write the figures (and per-image results) as JSON")
    ap.add_argument("--calibrate", type=Path, metavar="OUT.json",
                    help="fit MediaPipe-to-chord keypoint offsets on the images measured (use --split train) and "
                         "write them (see above)")
    args = ap.parse_args()
    from chord.recon.landmarks import HandLandmarker, calibrate_offsets

    reports = []
    with HandLandmarker(max_hands=1, min_confidence=0.5) as lm:
        for root in args.data:
            rep = measure(root, args.n, args.split, lm)
            reports.append(rep)
            err = "-" if rep.error_px_mean is None else f"{rep.error_px_mean:.1f} px mean, {rep.error_px_median:.1f} median"
            print(f"{root}: {rep.images} images, hand found in {rep.detection_rate:.1%}, landmark error {err}, "
                  + ("" if rep.right_rate is None else
                     f"called a right hand in {rep.right_rate:.1%} (their error {rep.error_px_right} px); "
                     f"on chord's keypoint definitions {rep.error_px_mapped_mean} px mean, "
                     f"{rep.error_px_mapped_median} median"))
            for cat, c in rep.per_category.items():
                print(f"    {cat:16s} found {c['detection_rate']:.0%} of {c['images']}, error {c['error_px_mean']}")
        if args.sheet:
            contact_sheet(args.data, 8, args.sheet, lm)
            print(f"contact sheet: {args.sheet}")
    if args.calibrate:
        pairs = [x for r in reports for x in r.results if x.found and x.right]
        offsets = calibrate_offsets(np.array([x.detected_uv for x in pairs]), np.array([x.true_uv for x in pairs]),
                                    np.ones(len(pairs), bool))
        args.calibrate.write_text(json.dumps({"detections": len(pairs), "data": [str(d) for d in args.data],
                                              "split": args.split, "offsets": offsets.round(4).tolist()}, indent=1))
        print(f"offsets from {len(pairs)} right-labelled detections ({args.calibrate}):")
        print("MEDIAPIPE_OFFSETS = np.array([\n    "
              + ",\n    ".join(", ".join(f"[{a:.4f}, {b:.4f}]" for a, b in offsets[i:i + 5]) for i in range(0, 21, 5))
              + "])")
    if args.json:
        args.json.write_text(json.dumps([{**r.summary(), "results": [asdict(x) for x in r.results]} for r in reports],
                                        indent=1))


if __name__ == "__main__":
    main()
