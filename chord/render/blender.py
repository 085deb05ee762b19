"""Optional photoreal RGB renders with Blender Cycles (CPU), a drop-in for :func:`chord.render.rgb.render_rgb`.

bpy needs numpy < 2 and chord uses numpy 2, so Blender runs as a subprocess in its own
Python environment (create one with ``scripts/setup_blender.sh``; point chord at it with the
``CHORD_BLENDER_PYTHON`` environment variable or the ``python`` argument). This module
converts a chord scene into a spec of Blender quantities, runs
``chord/render/blender_script.py`` (stdlib + numpy + bpy only) on it and composites the
linear RGBA result over the look's background, then post-processes it exactly as the fast
path does.

Conventions carried over (so the two renderers can be swapped):

- Geometry: the OpenCV camera frame is the Blender world frame; the Blender camera sits at
  the origin rotated 180 degrees about x (Blender cameras look down -z with +y up). With a
  horizontal sensor fit of width ``s`` (mm), lens ``f`` (mm), pixel aspect ``(ax, ay)`` and
  shift ``(sx, sy)``, Cycles projects a camera-frame point to
  ``u = fx X/Z + cx``, ``v = fy Y/Z + cy`` (pixel centres at integer + 0.5) with
  ``fx = f W / s``, ``fy = fx ax / ay``, ``cx = W/2 - sx W``, ``cy = H/2 + sy W ax / ay``
  (``intern/cycles/blender/camera.cpp``, ``blender_camera_viewplane``); a box pixel filter of
  width 1 makes each pixel average its own footprint, like the fast path's supersampling.
- Lights: Cycles lights a white Lambertian surface facing a sun of strength ``S`` (W/m^2)
  to ``S / pi`` and one at ``r`` metres from a point light of ``P`` watts to
  ``P / (4 pi^2 r^2)``; chord's "pi folded in" intensity ``I`` (the value that surface shows)
  therefore maps to ``S = pi I`` and ``P = 4 pi^2 I`` (``I`` at 1 m, inverse square beyond).
  Suns have angle 0 and points radius 0 (hard shadows, as the fast path's shadow rays);
  ``casts_shadows`` maps to ``use_shadow``.
- Ambient: a uniform world colour seen by diffuse and glossy rays (the fast path applies its
  ambient to both terms), invisible to the camera (film transparent). Unlike the fast path it
  is occluded (ambient occlusion) and light bounces between the meshes.
- Materials: Principled BSDF with base colour from a per-vertex colour attribute BAKED from
  ``Material.albedo`` at the vertices in the mesh's local frame (``RenderMesh.T_local_cam``),
  so solid textures carry over (textured meshes are first split 1-to-4 until their edges are
  a few times shorter than the texture scale: the same surface, finer colour samples);
  roughness and metallic as is; IOR 1.5 and ``Specular IOR Level = specular`` (Cycles scales
  F0 = 0.04 by ``2 * level``, i.e. F0 = 0.08 * specular, chord's convention).
- Shading normals: the fast path's crease-aware corner normals
  (:func:`chord.render.maps.corner_normals`, or ``RenderMesh.normals``) as Blender custom
  split normals (``Mesh.normals_split_custom_set``), smooth shading.
- Determinism: fixed Cycles seed (``look.noise_seed``), no adaptive sampling: the same spec
  gives the same image.

Differences that remain (it is a path tracer): ambient occlusion and inter-reflections,
Cycles' energy-conserving layering of specular over diffuse, a uniform (not graded) specular
environment, and Monte Carlo noise (shiny metal cavities are grainy at 16 spp; pass
``denoise=True`` or more ``samples``). About 1.2-1.7 s per 256^2 image at 16 spp for a hand and
a mug on 2 busy CPU cores, 0.55 s of it starting Python and bpy.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from chord.render.appearance import Light, Look, post_process
from chord.render.maps import corner_normals
from chord.render.rgb import MeshLike, RenderMesh

ENV_VAR = "CHORD_BLENDER_PYTHON"
SCRIPT = Path(__file__).with_name("blender_script.py")
SETUP_HINT = f"create one with scripts/setup_blender.sh and set the {ENV_VAR}=... line it prints"
SENSOR_WIDTH_MM = 36.0
SUN_STRENGTH_PER_INTENSITY = np.pi  # W/m^2 per unit of chord intensity
POINT_WATTS_PER_INTENSITY = 4.0 * np.pi**2  # W per unit of chord intensity at 1 m
MAX_BOUNCES = 4
TEXTURE_SAMPLES_PER_SCALE = 4.0  # textured meshes: mean edge <= texture scale / this ...
MAX_TEXTURE_SUBDIVISIONS = 2  # ... with at most this many 1-to-4 splits ...
MAX_SUBDIVIDED_FACES = 200_000  # ... and no more faces than this per mesh


# --------------------------------------------------------------------------- interpreter


@functools.lru_cache(maxsize=8)
def _bpy_version(python: str, mtime: float) -> str:
    """``bpy.app.version_string`` of an interpreter (cached per path and modification time)."""
    try:
        res = subprocess.run([python, "-c", "import bpy; print(bpy.app.version_string)"],
                             capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise ValueError(f"Blender Python {python} cannot be run ({e}); {SETUP_HINT}") from None
    if res.returncode != 0:
        lines = (res.stderr or res.stdout).strip().splitlines()
        why = lines[-1] if lines else f"exit status {res.returncode}"
        raise ValueError(f"Blender Python {python} cannot import bpy ({why}); {SETUP_HINT}")
    return res.stdout.strip().splitlines()[-1] if res.stdout.strip() else "?"


def blender_python(python: str | os.PathLike | None = None) -> Path:
    """The Python interpreter with bpy that renders: ``python``, else ``$CHORD_BLENDER_PYTHON``.

    The path is made absolute but symlinks are kept (a venv's ``bin/python`` is a symlink to
    the base interpreter, which has no bpy). Checked once per path by importing bpy.

    Raises:
        FileNotFoundError: none configured, or the path does not exist.
        ValueError: it cannot be run or cannot import bpy.
    """
    given = python if python is not None else os.environ.get(ENV_VAR)
    if not given:
        raise FileNotFoundError(f"no Blender Python configured (pass python= or set {ENV_VAR}); {SETUP_HINT}")
    path = Path(given).expanduser().absolute()
    if not path.is_file():
        raise FileNotFoundError(f"Blender Python {path} does not exist (or is not a file); {SETUP_HINT}")
    _bpy_version(str(path), path.stat().st_mtime)
    return path


# --------------------------------------------------------------------------- conversions


def blender_camera(K: np.ndarray, height: int, width: int) -> dict:
    """Blender camera and render settings that project like the OpenCV intrinsics ``K``.

    Horizontal sensor fit of ``SENSOR_WIDTH_MM``; the pixel aspect takes ``fx != fy`` (Blender
    needs both aspects >= 1, so the smaller is 1). See the module docstring for the formulas.

    Args:
        K: (3,3) intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` of the (height, width) image.
    Returns:
        dict of ``lens``, ``sensor_width`` (mm), ``shift_x``, ``shift_y``, ``pixel_aspect_x``,
        ``pixel_aspect_y`` (floats).
    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"K must be a finite (3,3) matrix, got shape {K.shape}")
    if K[0, 1] != 0 or K[1, 0] != 0 or not np.allclose(K[2], [0, 0, 1]):
        raise ValueError(f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K.tolist()}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (fx > 0 and fy > 0):
        raise ValueError(f"K needs fx, fy > 0, got {fx}, {fy}")
    if int(height) < 1 or int(width) < 1:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    lens = fx * SENSOR_WIDTH_MM / width
    if lens < 1.0:
        raise ValueError(f"fx = {fx} px is too wide a view for Blender (lens {lens:.3f} mm < 1 mm)")
    ratio = fy / fx  # = pixel_aspect_x / pixel_aspect_y
    ax, ay = (ratio, 1.0) if ratio >= 1 else (1.0, 1.0 / ratio)
    return {
        "lens": float(lens),
        "sensor_width": SENSOR_WIDTH_MM,
        "shift_x": float((width / 2 - cx) / width),
        "shift_y": float((cy - height / 2) / (width * ratio)),
        "pixel_aspect_x": float(ax),
        "pixel_aspect_y": float(ay),
    }


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """(3,3) rotation whose third column is the unit vector ``z``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a (3,3) rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    cands = np.array([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[m, m])
        q = np.zeros(4)
        q[0] = (R[m, j] - R[j, m]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + m] = (R[m, i] + R[i, m]) / s
    q = np.asarray(q, dtype=np.float64)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def blender_light(light: Light) -> dict:
    """A Blender light (world = camera frame) equivalent to a chord :class:`Light`.

    Directional -> SUN of strength ``pi * intensity`` whose local +z (it shines along -z)
    is ``light.direction``; point -> POINT of ``4 pi^2 * intensity`` watts at
    ``light.position``.

    Returns:
        dict of ``type``, ``color`` (3 floats), ``energy``, ``location`` (3 floats),
        ``rotation_quaternion`` (w, x, y, z), ``use_shadow``.
    """
    if light.kind == "directional":
        kind, energy = "SUN", SUN_STRENGTH_PER_INTENSITY * light.intensity
        R, location = _frame_with_z(light.direction), np.zeros(3)
    else:
        kind, energy = "POINT", POINT_WATTS_PER_INTENSITY * light.intensity
        R, location = np.eye(3), light.position
    return {
        "type": kind,
        "color": [float(c) for c in light.color],
        "energy": float(energy),
        "location": [float(x) for x in location],
        "rotation_quaternion": [float(q) for q in rotation_to_quaternion(R)],
        "use_shadow": bool(light.casts_shadows),
    }


def subdivide(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split every triangle into four at its edge midpoints (the surface does not change).

    Midpoints are shared between the faces of an edge; each new corner normal is the mean of
    the parent face's two corner normals (so shading interpolates as on the parent face).

    Args:
        vertices: (V,3); faces: (F,3); normals: (F,3,3) corner normals.
    Returns:
        vertices (V+E,3), faces (4F,3), normals (4F,3,3).
    """
    f = np.asarray(faces, dtype=np.int64)
    v = np.asarray(vertices, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    edges = np.sort(np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = len(v) + inverse.reshape(-1, 3)  # (F,3): midpoints of edges 01, 12, 20
    v_out = np.concatenate([v, 0.5 * (v[unique[:, 0]] + v[unique[:, 1]])])
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    f_out = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    na, nb, nc = n[:, 0], n[:, 1], n[:, 2]
    nab, nbc, nca = 0.5 * (na + nb), 0.5 * (nb + nc), 0.5 * (nc + na)
    n_out = np.concatenate([np.stack(t, 1) for t in ((na, nab, nca), (nab, nb, nbc), (nca, nbc, nc), (nab, nbc, nca))])
    n_out /= np.maximum(np.linalg.norm(n_out, axis=2, keepdims=True), 1e-30)
    return v_out, f_out, n_out


def _mean_edge(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    return float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).mean())


def _mesh_arrays(mesh: RenderMesh, material) -> dict[str, np.ndarray]:
    """Vertices, faces, corner normals and baked per-vertex albedo of one mesh (camera frame)."""
    v, f = mesh.vertices_cam, mesh.faces
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])  # repeated corners: no area
    normals = mesh.normals if mesh.normals is not None else corner_normals(v, f)
    f, normals = f[keep], normals[keep]
    if material.texture is not None:
        for _ in range(MAX_TEXTURE_SUBDIVISIONS):
            too_coarse = _mean_edge(v, f) > material.texture.scale / TEXTURE_SAMPLES_PER_SCALE
            if not too_coarse or 4 * len(f) > MAX_SUBDIVIDED_FACES:
                break
            v, f, normals = subdivide(v, f, normals)
    T = mesh.T_local_cam
    albedo = material.albedo(v @ T[:3, :3].T + T[:3, 3])
    return {
        "vertices": v.astype(np.float32),
        "faces": f.astype(np.int32),
        "colors": np.asarray(albedo, dtype=np.float32),
        "normals": normals.reshape(-1, 3).astype(np.float32),
    }


def write_scene_spec(
    folder: str | os.PathLike,
    meshes: Sequence[MeshLike],
    K: np.ndarray,
    height: int,
    width: int,
    look: Look,
    samples: int = 16,
    denoise: bool = False,
    max_bounces: int = MAX_BOUNCES,
    threads: int = 0,
) -> Path:
    """Write the scene spec that ``blender_script.py`` renders (see its docstring for the format).

    Writes ``folder/scene.json`` and ``folder/meshes.npz``; meshes without faces are left out.
    ``threads``: Cycles CPU threads (0: all cores).

    Returns:
        the path of ``scene.json``.
    """
    meshes = [m if isinstance(m, RenderMesh) else RenderMesh(*m) for m in meshes]
    if len(look.materials) != len(meshes):
        raise ValueError(f"look has {len(look.materials)} materials for {len(meshes)} meshes")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples}")
    if int(threads) != threads or threads < 0:
        raise ValueError(f"threads must be a non-negative integer (0: all cores), got {threads}")
    camera = blender_camera(K, height, width)
    folder = Path(folder)
    arrays, mesh_specs = {}, []
    for mesh, mat in zip(meshes, look.materials, strict=True):
        if len(mesh.faces) == 0:
            continue
        i = len(mesh_specs)
        for key, value in _mesh_arrays(mesh, mat).items():
            arrays[f"{key}_{i}"] = value
        mesh_specs.append({"roughness": mat.roughness, "metallic": mat.metalness, "specular_ior_level": mat.specular})
    spec = {
        "format": "chord-blender-scene",
        "version": 1,
        "width": int(width),
        "height": int(height),
        "samples": int(samples),
        "seed": int(look.noise_seed) % 2**31,
        "denoise": bool(denoise),
        "max_bounces": int(max_bounces),
        "threads": int(threads),
        "camera": camera,
        "meshes": mesh_specs,
        "lights": [blender_light(light) for light in look.lights],
        "world_color": [float(c) for c in look.ambient],
    }
    np.savez(folder / "meshes.npz", **arrays)
    path = folder / "scene.json"
    path.write_text(json.dumps(spec, indent=1))
    return path


# --------------------------------------------------------------------------- rendering


def _run_blender(python: Path, spec_dir: Path, timeout: float) -> np.ndarray:
    """Run the script on a spec folder; (H,W,4) float32 linear premultiplied RGBA."""
    try:
        res = subprocess.run([str(python), str(SCRIPT), str(spec_dir)], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise TimeoutError(f"Blender render with {python} took longer than {timeout} s") from None
    out = spec_dir / "render.npy"
    if res.returncode != 0 or not out.is_file():
        # the traceback's last line is on stderr; Blender's render log goes to stdout
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()] or [ln for ln in res.stdout.splitlines() if ln.strip()]
        why = lines[-1].strip() if lines else "no output"
        raise RuntimeError(f"Blender render with {python} {SCRIPT} failed (exit {res.returncode}): {why}")
    return np.load(out, allow_pickle=False)


def render_linear_blender(
    meshes: Sequence[MeshLike],
    K: np.ndarray,
    height: int,
    width: int,
    look: Look,
    samples: int = 16,
    python: str | os.PathLike | None = None,
    timeout: float = 120,
    denoise: bool = False,
    threads: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Cycles render composited over the look's background, linear RGB (like ``render_linear``).

    Args: as :func:`render_rgb_blender`.
    Returns:
        image (H,W,3) float64 linear RGB (not clipped), and alpha (H,W) float64 coverage.
    """
    if look.background.shape != (height, width, 3):
        raise ValueError(f"look background is {look.background.shape}, the image is {(height, width, 3)}")
    exe = blender_python(python)
    with tempfile.TemporaryDirectory(prefix="chord_blender_") as tmp:
        write_scene_spec(tmp, meshes, K, height, width, look, samples, denoise, threads=threads)
        rgba = _run_blender(exe, Path(tmp), timeout).astype(np.float64)
    if rgba.shape != (height, width, 4) or not np.isfinite(rgba).all():
        raise RuntimeError(f"Blender render with {exe} returned a {rgba.shape} image, expected {(height, width, 4)}")
    alpha = np.clip(rgba[..., 3], 0.0, 1.0)
    image = rgba[..., :3] + (1.0 - alpha)[..., None] * look.background
    return image, alpha


def render_rgb_blender(
    meshes: Sequence[MeshLike],
    K: np.ndarray,
    height: int,
    width: int,
    look: Look,
    samples: int = 16,
    python: str | os.PathLike | None = None,
    timeout: float = 120,
    denoise: bool = False,
    threads: int = 0,
) -> np.ndarray:
    """A path-traced image of meshes over the look's background: same contract as ``render_rgb``.

    Args:
        meshes: :class:`~chord.render.rgb.RenderMesh` (or tuples), camera frame, metres;
            ``look.materials[i]`` shades ``meshes[i]``.
        K: (3,3) intrinsics of the (height, width) output image (OpenCV, no skew).
        look: materials, lights, ambient, (height, width, 3) background, post-processing.
        samples: Cycles samples per pixel.
        python: interpreter with bpy (default ``$CHORD_BLENDER_PYTHON``), see :func:`blender_python`.
        timeout: seconds before the Blender subprocess is killed (``TimeoutError``).
        denoise: run Cycles' OpenImageDenoise on the result.
        threads: Cycles CPU threads (0: all cores; set it when several renders run in parallel).
    Returns:
        (H,W,3) float32 sRGB in [0,1].
    """
    image, _ = render_linear_blender(meshes, K, height, width, look, samples, python, timeout, denoise, threads)
    return post_process(image, look.blur_sigma, look.noise_sigma, look.noise_seed)
