"""Checks with real Cycles that every rig camera renders exactly the Rust camera model.

For each camera, Blender renders (1 sample, box filter of width 0.01 px) an emissive sphere
around the camera whose colour encodes the direction of the ray Cycles traced through each
pixel centre, using the settings `synthgen rigs show RIG --blender` prints. The script
reprojects every direction with the synthgen camera model (the formulas of
generator/src/rig/projection.rs, restated below) and fails if a pixel lands more than
MAX_PIXEL_ERROR away from its own centre, or if Cycles traces a ray where the model has none
(or the reverse) farther than MAX_RIM_DISTANCE from a fisheye's image-circle rim.

    python tests/blender/check_rig_cameras.py path/to/synthgen

Needs the `bpy` module (pip install "bpy==4.5.*", CPython 3.11) and numpy (bpy's own).
"""
import json
import math
import os
import subprocess
import sys
import tempfile

import bpy
import numpy as np
from mathutils import Matrix

MAX_PIXEL_ERROR = 0.02
MAX_RIM_DISTANCE = 0.01

# Cases the presets do not cover: off-centre and portrait pinholes (Blender shift and sensor
# fit), a non-square fisheye with a circle beyond 180 degrees, all at non-trivial poses.
CUSTOM_RIG = """
name = "cycles-check"
mounting = "head_mounted"

[[cameras]]
name = "offcentre"
model = "pinhole"
[cameras.intrinsics]
fx = 500.0
fy = 500.0
cx = 300.25
cy = 270.5
width = 640
height = 480
[cameras.rig_from_camera]
rotation = [[0.8660254, 0.0, 0.5], [0.0, 1.0, 0.0], [-0.5, 0.0, 0.8660254]]
translation = [0.1, -0.2, 0.3]

[[cameras]]
name = "portrait"
model = "pinhole"
[cameras.intrinsics]
fx = 410.0
fy = 410.0
cx = 150.0
cy = 330.0
width = 320
height = 640
[cameras.rig_from_camera]
rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
translation = [0.0, 0.0, 0.0]

[[cameras]]
name = "wide-fisheye"
model = "fisheye_equidistant"
[cameras.intrinsics]
fx = 146.67719555349075
fy = 110.00789666511805
cx = 255.5
cy = 191.5
width = 512
height = 384
fov_max_deg = 200.0
[cameras.rig_from_camera]
rotation = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
translation = [0.0, 0.5, 0.0]
"""


def model_ray(camera, u, v):
    """Unit rays (camera frame) at pixels (u, v) and whether the model has a ray there."""
    k = camera["intrinsics"]
    mx, my = (u - k["cx"]) / k["fx"], (v - k["cy"]) / k["fy"]
    if camera["model"] == "pinhole":
        d = np.stack([mx, my, np.ones_like(mx)], -1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True), np.ones(mx.shape, bool)
    theta = np.hypot(mx, my)
    s = np.where(theta > 0, np.sin(theta) / np.where(theta > 0, theta, 1), 1.0)
    inside = theta <= 0.5 * math.radians(k["fov_max_deg"])
    return np.stack([s * mx, s * my, np.cos(theta)], -1), inside


def model_project(camera, d):
    k = camera["intrinsics"]
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    if camera["model"] == "pinhole":
        return k["fx"] * x / z + k["cx"], k["fy"] * y / z + k["cy"]
    rho = np.hypot(x, y)
    s = np.where(rho > 0, np.arctan2(rho, z) / np.where(rho > 0, rho, 1), 0.0)
    return k["cx"] + k["fx"] * s * x, k["cy"] + k["fy"] * s * y


def render_directions(settings, path):
    """Renders the world direction of each pixel's ray; returns (H, W, 3), top row first."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 0.01
    scene.render.resolution_x = settings["resolution_x"]
    scene.render.resolution_y = settings["resolution_y"]
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1
    scene.view_settings.view_transform = "Raw"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    data = bpy.data.cameras.new("camera")
    for key, value in settings["data"].items():
        setattr(data, key, value)
    camera = bpy.data.objects.new("camera", data)
    scene.collection.objects.link(camera)
    camera.matrix_world = Matrix(settings["matrix_world"])
    scene.camera = camera

    centre = [row[3] for row in settings["matrix_world"][:3]]
    bpy.ops.mesh.primitive_uv_sphere_add(radius=50, location=centre)
    material = bpy.data.materials.new("direction")
    material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    nodes.clear()
    geometry = nodes.new("ShaderNodeNewGeometry")
    encode = nodes.new("ShaderNodeVectorMath")  # colour = (1 + D) / 2 with D = -Incoming
    encode.operation = "MULTIPLY_ADD"
    encode.inputs[1].default_value = (-0.5, -0.5, -0.5)
    encode.inputs[2].default_value = (0.5, 0.5, 0.5)
    emission = nodes.new("ShaderNodeEmission")
    output = nodes.new("ShaderNodeOutputMaterial")
    links.new(geometry.outputs["Incoming"], encode.inputs[0])
    links.new(encode.outputs[0], emission.inputs["Color"])
    links.new(emission.outputs[0], output.inputs["Surface"])
    bpy.context.active_object.data.materials.append(material)

    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(path)
    image.colorspace_settings.name = "Non-Color"
    w, h = settings["resolution_x"], settings["resolution_y"]
    rgba = np.array(image.pixels[:], dtype=np.float64).reshape(h, w, 4)[::-1]
    return 2.0 * rgba[..., :3] - 1.0


def check_camera(camera, settings, path):
    directions = render_directions(settings, path)
    traced = np.abs(np.linalg.norm(directions, axis=-1) - 1.0) < 0.01  # black = no ray
    world_from_camera = np.array(settings["matrix_world"])[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    d_camera = directions @ world_from_camera  # R^T d for every pixel
    h, w = directions.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    _, has_ray = model_ray(camera, u, v)
    both = traced & has_ray
    pu, pv = model_project(camera, d_camera)
    error = np.hypot(pu - u, pv - v)[both]
    mismatch = traced ^ has_ray
    rim = 0.0
    if mismatch.any():
        k = camera["intrinsics"]
        theta = np.hypot((u - k["cx"]) / k["fx"], (v - k["cy"]) / k["fy"])
        rim = float((np.abs(theta - 0.5 * math.radians(k.get("fov_max_deg", 0.0))) * k["fx"])[mismatch].max())
    ok = both.any() and error.max() <= MAX_PIXEL_ERROR and rim <= MAX_RIM_DISTANCE
    print(f"{'ok  ' if ok else 'FAIL'} {camera['name']:<14} {camera['model']:<20} {w}x{h}: "
          f"{both.sum()} pixels, reprojection error max {error.max():.4f} px, mean {error.mean():.4f} px; "
          f"{mismatch.sum()} ray/no-ray disagreements, farthest {rim:.4f} px from the rim", flush=True)
    return ok


def main():
    synthgen = sys.argv[1]
    workdir = tempfile.mkdtemp(prefix="rig-cycles-check-")
    custom = os.path.join(workdir, "custom.toml")
    with open(custom, "w") as f:
        f.write(CUSTOM_RIG)
    all_ok = True
    for rig_arg in ["stereo-headset", "quad-headset", "studio-18", custom]:
        show = lambda *flags: json.loads(subprocess.run([synthgen, "rigs", "show", rig_arg, *flags],
                                                        check=True, capture_output=True, text=True).stdout)
        rig, settings = show("--json"), show("--blender")
        print(f"rig {rig['name']}", flush=True)
        for camera, entry in zip(rig["cameras"], settings):
            assert camera["name"] == entry["camera"]
            path = os.path.join(workdir, f"{rig['name']}-{camera['name']}.exr")
            all_ok &= check_camera(camera, entry["blender"], path)
    sys.exit(0 if all_ok else 1)


if __name__ == "__main__":
    main()
