"""Render one chord scene spec with Blender Cycles (CPU); run by the bpy Python, not by chord.

Usage: ``<python with bpy> blender_script.py SPEC_DIR``

This file is executed in Blender's own Python environment (bpy needs numpy < 2): it imports
only the standard library, numpy and bpy. :mod:`chord.render.blender` writes the spec and
reads the result; every chord convention (OpenCV camera, light units, materials) has
already been converted to Blender quantities there, so this script only applies them:

- ``SPEC_DIR/scene.json``: ``width``, ``height``, ``samples``, ``seed``, ``denoise``,
  ``max_bounces``, ``threads`` (0: all cores); ``camera``: ``lens``, ``sensor_width``,
  ``shift_x``, ``shift_y``, ``pixel_aspect_x``, ``pixel_aspect_y`` (horizontal sensor fit;
  the camera sits at the world origin rotated 180 degrees about x, so the world frame is the
  OpenCV camera frame); ``meshes``: ``roughness``, ``metallic``, ``specular_ior_level`` each;
  ``lights``: ``type`` (SUN / POINT), ``color``, ``energy``, ``location``,
  ``rotation_quaternion`` (w, x, y, z), ``use_shadow``; ``world_color``: a uniform
  environment seen by diffuse and glossy rays, not by the camera.
- ``SPEC_DIR/meshes.npz``: per mesh ``i``: ``vertices_i`` (V,3) world = camera frame,
  ``faces_i`` (F,3), ``colors_i`` (V,3) linear base colour per vertex, ``normals_i`` (F*3,3)
  per-corner shading normals (Blender custom split normals, smooth shading).
- Output ``SPEC_DIR/render.npy``: (H,W,4) float32 linear RGBA, premultiplied alpha
  (film transparent), rows top to bottom.
"""

import json
import sys
from pathlib import Path

import bpy
import numpy as np

COLOR_ATTRIBUTE = "chord_albedo"


def _setup_render(scene, spec: dict, exr_path: Path) -> None:
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.render.resolution_x = int(spec["width"])
    scene.render.resolution_y = int(spec["height"])
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    threads = int(spec.get("threads", 0))
    scene.render.threads_mode = "FIXED" if threads > 0 else "AUTO"
    if threads > 0:
        scene.render.threads = threads
    cyc = scene.cycles
    cyc.samples = int(spec["samples"])
    cyc.use_adaptive_sampling = False
    cyc.seed = int(spec["seed"])
    cyc.use_animated_seed = False
    cyc.use_denoising = bool(spec["denoise"])
    cyc.pixel_filter_type = "BOX"  # each pixel averages its own footprint, as the fast path does
    cyc.filter_width = 1.0
    cyc.light_sampling_threshold = 0.0
    bounces = int(spec["max_bounces"])
    cyc.max_bounces = bounces
    cyc.diffuse_bounces = bounces
    cyc.glossy_bounces = bounces
    cyc.transmission_bounces = 0
    cyc.volume_bounces = 0
    cyc.transparent_max_bounces = 0
    cyc.caustics_reflective = False
    cyc.caustics_refractive = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    img = scene.render.image_settings
    img.file_format = "OPEN_EXR"
    img.color_mode = "RGBA"
    img.color_depth = "32"
    img.exr_codec = "ZIP"
    scene.render.filepath = str(exr_path)


def _setup_camera(scene, cam_spec: dict) -> None:
    cam = bpy.data.cameras.new("chord_camera")
    cam.type = "PERSP"
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = float(cam_spec["sensor_width"])
    cam.lens = float(cam_spec["lens"])
    cam.shift_x = float(cam_spec["shift_x"])
    cam.shift_y = float(cam_spec["shift_y"])
    cam.clip_start = float(cam_spec.get("clip_start", 1e-3))
    cam.clip_end = float(cam_spec.get("clip_end", 100.0))
    scene.render.pixel_aspect_x = float(cam_spec["pixel_aspect_x"])
    scene.render.pixel_aspect_y = float(cam_spec["pixel_aspect_y"])
    obj = bpy.data.objects.new("chord_camera", cam)
    obj.rotation_mode = "XYZ"
    obj.location = (0.0, 0.0, 0.0)
    obj.rotation_euler = (np.pi, 0.0, 0.0)  # Blender looks down -z with +y up; OpenCV: +z, -y up
    scene.collection.objects.link(obj)
    scene.camera = obj


def _material(name: str, mat_spec: dict):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    colour = nodes.new("ShaderNodeVertexColor")
    colour.layer_name = COLOR_ATTRIBUTE
    links.new(colour.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    bsdf.inputs["Roughness"].default_value = float(mat_spec["roughness"])
    bsdf.inputs["Metallic"].default_value = float(mat_spec["metallic"])
    bsdf.inputs["IOR"].default_value = 1.5
    bsdf.inputs["Specular IOR Level"].default_value = float(mat_spec["specular_ior_level"])
    return mat


def _add_mesh(scene, name: str, vertices, faces, colors, normals, mat) -> None:
    vertices = np.ascontiguousarray(vertices, dtype=np.float32)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    nf = len(faces)
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(vertices))
    me.vertices.foreach_set("co", vertices.ravel())
    me.loops.add(3 * nf)
    me.loops.foreach_set("vertex_index", faces.ravel())
    me.polygons.add(nf)
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * nf, 3, dtype=np.int32))
    me.update(calc_edges=True)
    if len(me.polygons) != nf or len(me.loops) != 3 * nf:
        raise ValueError(f"{name}: Blender kept {len(me.polygons)} of {nf} faces")
    me.shade_smooth()
    # Encoded custom split normals (exact to ~1e-4). NOT a float "custom_normal" corner
    # attribute: with bpy 5.0.1 the mesh reports those correctly but Cycles shades some faces
    # with wrong normals (wedges on a mug's flat bottom).
    me.normals_split_custom_set(np.asarray(normals, dtype=np.float32).reshape(-1, 3).tolist())
    attr = me.color_attributes.new(COLOR_ATTRIBUTE, "FLOAT_COLOR", "POINT")
    rgba = np.ones((len(vertices), 4), dtype=np.float32)
    rgba[:, :3] = colors
    attr.data.foreach_set("color", rgba.ravel())
    me.materials.append(mat)
    obj = bpy.data.objects.new(name, me)
    scene.collection.objects.link(obj)


def _add_light(scene, i: int, spec: dict) -> None:
    light = bpy.data.lights.new(f"chord_light_{i}", spec["type"])
    light.color = tuple(float(c) for c in spec["color"])
    light.energy = float(spec["energy"])
    light.use_shadow = bool(spec["use_shadow"])
    if spec["type"] == "SUN":
        light.angle = 0.0  # hard shadows, as the fast path's shadow rays
    else:
        light.shadow_soft_size = 0.0  # a true point light
    obj = bpy.data.objects.new(f"chord_light_{i}", light)
    obj.location = tuple(float(x) for x in spec["location"])
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = tuple(float(q) for q in spec["rotation_quaternion"])
    obj.visible_camera = False
    scene.collection.objects.link(obj)


def _setup_world(scene, colour) -> None:
    world = bpy.data.worlds.new("chord_world")
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background") or world.node_tree.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (float(colour[0]), float(colour[1]), float(colour[2]), 1.0)
    bg.inputs["Strength"].default_value = 1.0
    vis = world.cycles_visibility
    vis.camera = False
    vis.diffuse = True
    vis.glossy = True
    vis.transmission = False
    vis.scatter = False
    scene.world = world


def render(spec_dir: Path) -> Path:
    """Build the scene of ``spec_dir``, render it and write ``render.npy``; returns its path."""
    spec = json.loads((spec_dir / "scene.json").read_text())
    arrays = np.load(spec_dir / "meshes.npz")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    exr = spec_dir / "render.exr"
    _setup_render(scene, spec, exr)
    _setup_camera(scene, spec["camera"])
    for i, mat_spec in enumerate(spec["meshes"]):
        mat = _material(f"chord_material_{i}", mat_spec)
        _add_mesh(scene, f"chord_mesh_{i}", arrays[f"vertices_{i}"], arrays[f"faces_{i}"], arrays[f"colors_{i}"],
                  arrays[f"normals_{i}"], mat)
    for i, light_spec in enumerate(spec["lights"]):
        _add_light(scene, i, light_spec)
    _setup_world(scene, spec["world_color"])
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(exr))
    img.colorspace_settings.is_data = True  # the raw linear values, no colour transform
    w, h = img.size
    if (w, h) != (int(spec["width"]), int(spec["height"])):
        raise ValueError(f"{exr}: rendered {w}x{h}, expected {spec['width']}x{spec['height']}")
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    rgba = px.reshape(h, w, 4)[::-1]  # Blender images start at the bottom row
    out = spec_dir / "render.npy"
    np.save(out, np.ascontiguousarray(rgba))
    return out


if __name__ == "__main__":
    render(Path(sys.argv[-1]))
