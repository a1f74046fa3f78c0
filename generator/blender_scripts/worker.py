"""Persistent synthgen render worker: builds the scene once, then turns frame messages into pixels.

Runs inside Blender 4.5 (`python worker.py` with the `bpy` module, or
`blender -b --factory-startup --python worker.py --`). All geometry and every random choice
come from synthgen (Rust); this script only copies values into Blender datablocks and renders.

Protocol (stdin -> worker, worker -> stdout), every message framed the same way:
    u32 little-endian header length | header JSON (UTF-8) | `payload_bytes` raw bytes
The payload holds the header's `buffers` back to back, each `count` items of `dtype`.
Before the first message the worker writes MAGIC, so that anything Blender itself printed
to stdout before this script ran can be skipped. After that, stdout carries only protocol
messages: the original stdout is kept for the protocol and file descriptor 1 is pointed at
stderr (the worker's log), which is where Blender's own prints then go.

Messages in: setup (once), frame (many), quit. Messages out: hello, ready, frame_done, error.
"""

import json
import os
import struct
import sys
import time
import traceback

# ---------------------------------------------------------------------------------------------
# Arguments and protocol channel
# ---------------------------------------------------------------------------------------------

MAGIC = b"\x00SYNTHGEN-WORKER-1\n"
PROTOCOL_VERSION = 8

# Keep the real stdout for protocol messages; send every other write to fd 1 into the log.
PROTO_OUT = os.fdopen(os.dup(1), "wb", buffering=0)
os.dup2(2, 1)
PROTO_IN = sys.stdin.buffer

# There are no options yet; arguments after "--" are rejected so that a caller's typo shows.
ARGS = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
if ARGS:
    sys.stderr.write("worker.py takes no arguments, got %r\n" % (ARGS,))
    sys.exit(2)

import bpy  # noqa: E402  (imported after the redirect so its prints land in the log)
import mathutils  # noqa: E402
import numpy as np  # noqa: E402  (ships with bpy)

# synthgen's world frame (the head at rest: x right, y down, z forward) placed in Blender's
# z-up world: a rigid turn of the whole scene (-90 degrees about x takes up, -y, to +z), so
# that the sky, which has no vector input, has its zenith above the headset. Cameras and
# meshes turn together: no pixel of the mask or depth moves.
BLENDER_FROM_WORLD = mathutils.Matrix.Rotation(-np.pi / 2, 4, "X")


def read_exact(n):
    chunks = []
    while n > 0:
        chunk = PROTO_IN.read(n)
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def read_message():
    """Returns (header dict, {buffer name: numpy array}) or None at end of input."""
    raw_len = read_exact(4)
    if raw_len is None:
        return None
    (header_len,) = struct.unpack("<I", raw_len)
    header = json.loads(read_exact(header_len).decode("utf-8"))
    payload = read_exact(header.get("payload_bytes", 0)) or b""
    buffers, offset = {}, 0
    for spec in header.get("buffers", []):
        dtype = np.dtype(spec["dtype"])
        buffers[spec["name"]] = np.frombuffer(payload, dtype, spec["count"], offset)
        offset += dtype.itemsize * spec["count"]
    if offset != len(payload):
        raise ValueError("payload has %d bytes, buffers describe %d" % (len(payload), offset))
    return header, buffers


def send(header):
    body = json.dumps(header).encode("utf-8")
    PROTO_OUT.write(struct.pack("<I", len(body)) + body)


def rss_bytes():
    """Resident memory of this process (Linux), so synthgen can watch for growth."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return None


# ---------------------------------------------------------------------------------------------
# Setup: render settings and device
# ---------------------------------------------------------------------------------------------

STAMP_FIELDS = [p.identifier for p in bpy.types.RenderSettings.bl_rna.properties
                if p.identifier.startswith("use_stamp")]


def cycles_devices():
    prefs = bpy.context.preferences.addons["cycles"].preferences
    prefs.get_devices()
    return prefs, [{"type": d.type, "name": d.name} for d in prefs.devices]


def apply_render_settings(scene, r):
    scene.render.engine = "CYCLES"
    cyc = scene.cycles
    cyc.samples = r["samples"]
    cyc.use_adaptive_sampling = r["adaptive_threshold"] is not None
    if r["adaptive_threshold"] is not None:
        cyc.adaptive_threshold = r["adaptive_threshold"]
        cyc.adaptive_min_samples = r["adaptive_min_samples"]
    cyc.use_denoising = r["denoise"]
    if r["denoise"]:
        cyc.denoiser = "OPENIMAGEDENOISE"
    cyc.filter_width = r["filter_width"]
    cyc.max_bounces = r["max_bounces"]
    scene.render.threads_mode = "FIXED"
    scene.render.threads = r["threads"]
    scene.render.use_persistent_data = True
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    scene.render.use_border = False
    # 8-bit outputs must hold exact values (the mask) and be reproducible: no dithering noise.
    scene.render.dither_intensity = 0.0
    # Render metadata (date, render time) would make identical frames differ as files.
    for field in STAMP_FIELDS:
        setattr(scene.render, field, False)
    scene.render.use_compositing = True
    scene.view_settings.view_transform = r["view_transform"]
    # Motion blur: velocities come in metres per frame, which Cycles reads as per second.
    scene.render.fps, scene.render.fps_base = 1, 1.0

    prefs, devices = cycles_devices()
    if r["device"] == "CPU":
        cyc.device = "CPU"
    else:
        prefs.compute_device_type = r["device"]
        prefs.get_devices()
        matching = [d for d in prefs.devices if d.type == r["device"]]
        if not matching:
            raise RuntimeError("render device %s requested but Cycles found only %s"
                               % (r["device"], [d["type"] + ": " + d["name"] for d in devices]))
        for d in prefs.devices:
            d.use = d.type == r["device"]
        cyc.device = "GPU"


# ---------------------------------------------------------------------------------------------
# Scene: meshes with skin materials, cameras, world, compositor outputs (built once)
# ---------------------------------------------------------------------------------------------

def attribute(nodes, name):
    """A shader node reading the mesh's per-vertex attribute `name`."""
    node = nodes.new("ShaderNodeAttribute")
    node.attribute_type = "GEOMETRY"
    node.attribute_name = name
    return node


def mix_shader(links, nodes, fac, first, second):
    """`first` where `fac` is 0, `second` where it is 1; returns the mix's output socket."""
    mix = nodes.new("ShaderNodeMixShader")
    links.new(fac, mix.inputs["Fac"])
    links.new(first, mix.inputs[1])
    links.new(second, mix.inputs[2])
    return mix.outputs["Shader"]


def math(links, nodes, operation, a, b, name=None):
    """A Math node computing `a operation b` (sockets or numbers); returns its output."""
    node = nodes.new("ShaderNodeMath")
    node.operation = operation
    if name is not None:
        node.name = name
    for socket, value in zip(node.inputs, (a, b)):
        if isinstance(value, (int, float)):
            socket.default_value = value
        else:
            links.new(value, socket)
    return node.outputs["Value"]


def fade(links, nodes, value, name):
    """1 where `value` is at most the node's From Min, 0 from its From Max (set per hand),
    smooth in between; returns its output."""
    node = nodes.new("ShaderNodeMapRange")
    node.name = name
    node.interpolation_type = "SMOOTHSTEP"
    node.inputs["To Min"].default_value = 1.0
    node.inputs["To Max"].default_value = 0.0
    links.new(value, node.inputs["Value"])
    return node.outputs["Result"]


def mix_color(links, nodes, name, fac, a=None, blend="MIX"):
    """An RGBA Mix node named `name`: `a` (or its own A colour) toward its B colour by `fac`."""
    node = nodes.new("ShaderNodeMix")
    node.name = name
    node.data_type = "RGBA"
    node.blend_type = blend
    links.new(fac, node.inputs["Factor"])
    if a is not None:
        links.new(a, node.inputs["A"])
    return node


def build_skin_material(name):
    """Principled skin with subsurface scattering; tone varies with noise in rest-pose space
    and with the regions synthgen computed per vertex (regions.rs): palmar tone, redness,
    flexion creases and dorsal wrinkles at the digits' joints, the palm's major creases, nails
    with their lunulae.

    The noise reads the mesh attribute "rest" (rest-pose positions), so blotches and pores
    move with the skin instead of swimming through it as the hand deforms. Flexion creases and
    the lunula are lines drawn at values of "digit", which is linear along each bone; the palm
    lines where each "palm_line<i>" (a distance in the palm's plane) is near 0.
    """
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.subsurface_method = "RANDOM_WALK"

    # Nails: a glossier, non-scattering surface wherever the vertex attribute "nail" is 1,
    # paler at the root (the lunula, fading out over the digit coordinates lunula_fade).
    digit = attribute(nodes, "digit").outputs["Fac"]
    nail = nodes.new("ShaderNodeBsdfPrincipled")
    nail.name = "nail"
    nail.inputs["Coat Weight"].default_value = 0.3
    lunula = mix_color(links, nodes, "lunula", fade(links, nodes, digit, "lunula_fade"))
    links.new(lunula.outputs["Result"], nail.inputs["Base Color"])
    skin_or_nail = mix_shader(links, nodes, attribute(nodes, "nail").outputs["Fac"], bsdf.outputs["BSDF"], nail.outputs["BSDF"])
    # Sleeve: fabric wherever the vertex attribute "arm" (distance toward the elbow) passes the cuff.
    fabric = nodes.new("ShaderNodeBsdfPrincipled")
    fabric.name = "sleeve"
    fabric.inputs["Sheen Weight"].default_value = 0.5
    cuff = nodes.new("ShaderNodeMath")
    cuff.name = "cuff"
    cuff.operation = "GREATER_THAN"
    links.new(attribute(nodes, "arm").outputs["Fac"], cuff.inputs[0])
    covered = mix_shader(links, nodes, cuff.outputs["Value"], skin_or_nail, fabric.outputs["BSDF"])
    links.new(covered, out.inputs["Surface"])

    rest = attribute(nodes, "rest")
    mapping = nodes.new("ShaderNodeMapping")  # location = per-sequence noise offset
    mapping.name = "noise_offset"
    links.new(rest.outputs["Vector"], mapping.inputs["Vector"])

    blotch = nodes.new("ShaderNodeTexNoise")
    blotch.name = "blotch"
    blotch.inputs["Detail"].default_value = 4.0
    links.new(mapping.outputs["Vector"], blotch.inputs["Vector"])
    pores = nodes.new("ShaderNodeTexNoise")
    pores.name = "pores"
    pores.inputs["Detail"].default_value = 2.0
    links.new(mapping.outputs["Vector"], pores.inputs["Vector"])

    # albedo: the back's tone toward the palm's, blotches, redness, then darker at creases
    # (and optionally the user texture)
    palm_tone = mix_color(links, nodes, "palm_tone", attribute(nodes, "palm").outputs["Fac"])
    blotch_fac = nodes.new("ShaderNodeMath")
    blotch_fac.name = "blotch_strength"
    blotch_fac.operation = "MULTIPLY"
    blotch_fac.use_clamp = True
    links.new(blotch.outputs["Fac"], blotch_fac.inputs[0])
    tone = mix_color(links, nodes, "tone", blotch_fac.outputs["Value"], palm_tone.outputs["Result"])
    flush = mix_color(links, nodes, "flush", attribute(nodes, "flush").outputs["Fac"], tone.outputs["Result"])
    # A crease: within crease_width of an integer digit coordinate, where "crease" says one shows.
    near_joint = fade(links, nodes, math(links, nodes, "PINGPONG", digit, 0.5), "crease_width")
    flexion = math(links, nodes, "MULTIPLY", near_joint, attribute(nodes, "crease").outputs["Fac"])
    # The palm's major creases: where a line's |distance| plus its gap (which tapers it and
    # keeps it on palmar skin) is within palm_line_width metres of 0.
    nearest = None
    for i in range(3):
        distance = math(links, nodes, "ABSOLUTE", attribute(nodes, "palm_line%d" % i).outputs["Fac"], 0.0)
        line = math(links, nodes, "ADD", distance, attribute(nodes, "palm_line%d_gap" % i).outputs["Fac"])
        nearest = line if nearest is None else math(links, nodes, "MINIMUM", nearest, line)
    crease = math(links, nodes, "MAXIMUM", flexion, fade(links, nodes, nearest, "palm_line_width"))
    creased = mix_color(links, nodes, "crease_color", crease, flush.outputs["Result"], "MULTIPLY")
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = "UVMap"
    albedo = nodes.new("ShaderNodeTexImage")
    albedo.name = "albedo_texture"
    links.new(uv.outputs["UV"], albedo.inputs["Vector"])
    textured = nodes.new("ShaderNodeMix")
    textured.name = "albedo_texture_weight"
    textured.data_type = "RGBA"
    textured.blend_type = "MULTIPLY"
    links.new(creased.outputs["Result"], textured.inputs["A"])
    links.new(albedo.outputs["Color"], textured.inputs["B"])
    links.new(textured.outputs["Result"], bsdf.inputs["Base Color"])

    # height = pores - crease depth + transverse wrinkles over the knuckles
    wave = math(links, nodes, "PINGPONG", math(links, nodes, "MULTIPLY", digit, 1.0, "wrinkle_frequency"), 0.5)
    knuckle = math(links, nodes, "MULTIPLY", wave, attribute(nodes, "knuckle").outputs["Fac"])
    wrinkles = math(links, nodes, "MULTIPLY", knuckle, 1.0, "wrinkle_depth")
    height = math(links, nodes, "SUBTRACT", pores.outputs["Fac"], math(links, nodes, "MULTIPLY", crease, 1.0, "crease_depth"))
    bump = nodes.new("ShaderNodeBump")
    bump.name = "pore_strength"
    links.new(math(links, nodes, "ADD", height, wrinkles), bump.inputs["Height"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def assign(target, attr, value):
    """Writes a property only when its value changes: every write tags the datablock for a
    Cycles resync, and an HDRI touched that way rebuilds its importance map (seconds)."""
    current = getattr(target, attr)
    if isinstance(value, (list, tuple)):
        if np.array_equal(np.asarray(current, np.float32), np.asarray(value, np.float32)):
            return
    elif isinstance(value, float):
        if np.float32(current) == np.float32(value):
            return
    elif current == value:
        return
    setattr(target, attr, value)


def apply_skin(mat, s):
    nodes = mat.node_tree.nodes
    bsdf = nodes["Principled BSDF"].inputs
    values = [
        (nodes["noise_offset"].inputs["Location"], s["noise_offset"]),
        (nodes["blotch"].inputs["Scale"], s["blotch_scale"]),
        (nodes["pores"].inputs["Scale"], s["pore_scale"]),
        (nodes["blotch_strength"].inputs[1], s["blotch_strength"]),
        (nodes["palm_tone"].inputs["A"], list(s["base_color"]) + [1.0]),
        (nodes["palm_tone"].inputs["B"], list(s["palm_color"]) + [1.0]),
        (nodes["tone"].inputs["B"], list(s["blotch_color"]) + [1.0]),
        (nodes["flush"].inputs["B"], list(s["flush_color"]) + [1.0]),
        (nodes["crease_color"].inputs["B"], list(s["crease_color"]) + [1.0]),
        (nodes["crease_width"].inputs["From Max"], s["crease_width"]),
        (nodes["crease_depth"].inputs[1], s["crease_depth"]),
        (nodes["palm_line_width"].inputs["From Max"], s["palm_line_width"]),
        (nodes["wrinkle_frequency"].inputs[1], s["wrinkle_frequency"]),
        (nodes["wrinkle_depth"].inputs[1], s["wrinkle_depth"]),
        (nodes["pore_strength"].inputs["Strength"], s["pore_strength"]),
        (bsdf["Roughness"], s["roughness"]),
        (bsdf["Specular IOR Level"], s["specular_ior_level"]),
        (bsdf["IOR"], s["ior"]),
        (bsdf["Subsurface Weight"], s["subsurface_weight"]),
        (bsdf["Subsurface Radius"], s["subsurface_radius"]),
        (bsdf["Subsurface Scale"], s["subsurface_scale"]),
    ]
    values += [
        (nodes["lunula"].inputs["A"], list(s["nail_color"]) + [1.0]),
        (nodes["lunula"].inputs["B"], list(s["lunula_color"]) + [1.0]),
        (nodes["lunula_fade"].inputs["From Min"], s["lunula_fade"][0]),
        (nodes["lunula_fade"].inputs["From Max"], s["lunula_fade"][1]),
        (nodes["nail"].inputs["Roughness"], s["nail_roughness"]),
    ]
    sleeve = s["sleeve"]
    fabric = nodes["sleeve"].inputs
    if sleeve is None:
        values.append((nodes["cuff"].inputs[1], 1e6))  # no vertex is that far up the arm
    else:
        values += [
            (nodes["cuff"].inputs[1], sleeve["cuff_m"]),
            (fabric["Base Color"], list(sleeve["color"]) + [1.0]),
            (fabric["Roughness"], sleeve["roughness"]),
        ]
    texture = nodes["albedo_texture"]
    weight = nodes["albedo_texture_weight"].inputs["Factor"]
    if s["albedo_texture"] is None:
        values.append((weight, 0.0))
    else:
        assign(texture, "image", load_image(texture.image, s["albedo_texture"], "sRGB"))
        values.append((weight, s["albedo_texture_weight"]))
    for socket, value in values:
        assign(socket, "default_value", value)


def load_image(current, path, colorspace):
    """Keeps at most one image per slot: a new path replaces (and frees) the previous image."""
    if current is not None and current.filepath == path:
        return current
    image = bpy.data.images.load(path, check_existing=True)
    if image.size[0] * image.size[1] == 0:  # else Cycles renders it magenta and carries on
        raise ValueError("%s: Blender loaded no pixels from this image" % path)
    image.colorspace_settings.name = colorspace
    if current is not None and current.users <= 1:
        bpy.data.images.remove(current)
    return image


def build_mesh(scene, spec, index, buffers, moving):
    n, t = spec["vertex_count"], spec["triangle_count"]
    tris = buffers["mesh%d.triangles" % index]
    rest = buffers["mesh%d.rest" % index]
    uvs = buffers["mesh%d.uv" % index]
    mesh = bpy.data.meshes.new(spec["name"])
    mesh.vertices.add(n)
    mesh.vertices.foreach_set("co", rest)
    mesh.loops.add(3 * t)
    mesh.loops.foreach_set("vertex_index", tris.astype(np.int32))
    mesh.polygons.add(t)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * t, 3, dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(t, dtype=bool))
    mesh.update(calc_edges=True)
    if mesh.validate(verbose=True):
        raise ValueError("mesh %s: Blender rejected the triangles (see log)" % spec["name"])
    mesh.uv_layers.new(name="UVMap").uv.foreach_set("vector", uvs)
    mesh.attributes.new("rest", "FLOAT_VECTOR", "POINT").data.foreach_set("vector", rest)
    for attribute in spec["attributes"]:  # regions.rs: arm, nail, palm, digit, ...
        mesh.attributes.new(attribute, "FLOAT", "POINT").data.foreach_set("value", buffers["mesh%d.%s" % (index, attribute)])
    if moving:  # Cycles' motion from a "velocity" attribute: the vector pass, then the blur
        mesh.attributes.new("velocity", "FLOAT_VECTOR", "POINT")
    mesh.materials.append(build_skin_material(spec["name"] + "_skin"))
    obj = bpy.data.objects.new(spec["name"], mesh)
    obj.matrix_world = BLENDER_FROM_WORLD  # the vertices are in synthgen's world frame
    obj.pass_index = spec["pass_index"]  # the value this object gets in the instance mask
    scene.collection.objects.link(obj)
    return obj


def build_world(scene):
    """The environment map, or the physical sky, lights the scene and is its background; where
    a background plate is set, camera rays see the plate instead (window coordinates, cropped
    to fill the frame), while every other ray still sees the map or sky."""
    world = bpy.data.worlds.new("hdri")
    world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    nodes.clear()
    coords = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    env = nodes.new("ShaderNodeTexEnvironment")
    background = nodes.new("ShaderNodeBackground")
    links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    sky = nodes.new("ShaderNodeTexSky")
    sky.sky_type = "NISHITA"
    sky.sun_disc = True
    use_sky = nodes.new("ShaderNodeMix")
    use_sky.data_type = "RGBA"
    links.new(env.outputs["Color"], use_sky.inputs["A"])
    links.new(sky.outputs["Color"], use_sky.inputs["B"])
    links.new(use_sky.outputs["Result"], background.inputs["Color"])

    fit = nodes.new("ShaderNodeMapping")  # per camera: the plate's crop to the frame's aspect
    plate = nodes.new("ShaderNodeTexImage")
    plate.extension = "EXTEND"
    plate_background = nodes.new("ShaderNodeBackground")
    links.new(coords.outputs["Window"], fit.inputs["Vector"])
    links.new(fit.outputs["Vector"], plate.inputs["Vector"])
    links.new(plate.outputs["Color"], plate_background.inputs["Color"])
    use_plate = nodes.new("ShaderNodeMath")  # camera ray × plate enabled
    use_plate.operation = "MULTIPLY"
    links.new(nodes.new("ShaderNodeLightPath").outputs["Is Camera Ray"], use_plate.inputs[0])
    seen = mix_shader(links, nodes, use_plate.outputs["Value"], background.outputs["Background"], plate_background.outputs["Background"])
    links.new(seen, nodes.new("ShaderNodeOutputWorld").inputs["Surface"])
    scene.world = world
    return {"mapping": mapping, "env": env, "sky": sky, "use_sky": use_sky, "background": background, "plate": plate,
            "plate_fit": fit, "use_plate": use_plate}


# Half the side of the ground plane, metres: the camera's clip distance, so that it reaches
# the horizon to within a pixel.
GROUND_HALF_SIDE = 1e4


def build_ground(scene):
    """The level ground under a sky (which is black below its horizon): a diffuse plane whose
    albedo varies by noise at metre scale, lit by the sky like the hands. Its pass index is 0,
    the background's, so the mask leaves it out, and the compositor zeroes depth off the hands."""
    s = GROUND_HALF_SIDE
    mesh = bpy.data.meshes.new("ground")
    mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
    material = bpy.data.materials.new("ground")
    material.use_nodes = True
    nodes, links = material.node_tree.nodes, material.node_tree.links
    bsdf = nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 0.9
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 0.5
    noise.inputs["Detail"].default_value = 8.0
    links.new(nodes.new("ShaderNodeTexCoord").outputs["Object"], noise.inputs["Vector"])
    variation = nodes.new("ShaderNodeMapRange")  # noise about 0.5 -> a factor about 1
    variation.inputs["To Min"].default_value = 0.4
    variation.inputs["To Max"].default_value = 1.6
    links.new(noise.outputs["Fac"], variation.inputs["Value"])
    albedo = nodes.new("ShaderNodeRGB")
    tinted = nodes.new("ShaderNodeMix")
    tinted.data_type = "RGBA"
    tinted.blend_type = "MULTIPLY"
    tinted.inputs["Factor"].default_value = 1.0
    links.new(albedo.outputs["Color"], tinted.inputs["A"])
    links.new(variation.outputs["Result"], tinted.inputs["B"])
    links.new(tinted.outputs["Result"], bsdf.inputs["Base Color"])
    mesh.materials.append(material)
    obj = bpy.data.objects.new("ground", mesh)
    obj.pass_index = 0
    obj.hide_render = True
    scene.collection.objects.link(obj)
    return {"ground": obj, "ground_albedo": albedo}


def fit_plate(state, width, height):
    """Scales the plate's window coordinates about the centre so that it covers a
    width × height frame without distortion (the longer side is cropped)."""
    image = state["plate"].image
    if image is None or image.size[0] == 0 or image.size[1] == 0:
        return
    plate_aspect, frame_aspect = image.size[0] / image.size[1], width / height
    sx, sy = (frame_aspect / plate_aspect, 1.0) if plate_aspect > frame_aspect else (1.0, plate_aspect / frame_aspect)
    fit = state["plate_fit"].inputs
    assign(fit["Scale"], "default_value", [sx, sy, 1.0])
    assign(fit["Location"], "default_value", [0.5 * (1.0 - sx), 0.5 * (1.0 - sy), 0.0])


def build_camera(scene, spec, index, buffers, clip):
    data = bpy.data.cameras.new(spec["name"])
    data.clip_start, data.clip_end = clip
    obj = bpy.data.objects.new(spec["name"], data)
    scene.collection.objects.link(obj)
    # Cycles' depth pass is the ray length for panoramic cameras; synthgen supplies, per pixel,
    # the factor that turns it into depth along the camera's z axis (None: already z depth).
    z_from_ray = None
    if spec["z_from_ray_size"] is not None:
        w, h = spec["z_from_ray_size"]
        z_from_ray = bpy.data.images.new(spec["name"] + "_z_from_ray", w, h, float_buffer=True)
        z_from_ray.colorspace_settings.name = "Non-Color"
        rows = buffers["camera%d.z_from_ray" % index].reshape(h, w)[::-1]  # Blender: bottom-up
        rgba = np.repeat(rows[:, :, None], 4, axis=2).astype(np.float32)
        z_from_ray.pixels.foreach_set(rgba.ravel())
        z_from_ray.pack()
    return {"object": obj, "z_from_ray": z_from_ray, "noise": None}


def build_compositor(scene, r):
    """RGB, depth (float EXR) and instance mask (8-bit PNG, exact values) as File Output slots.

    The RGB image goes through the File Output node too: `render(write_still=True)` would
    add Cycles' timing statistics to the file's metadata, so that equal frames differ.
    """
    view_layer = scene.view_layers[0]
    view_layer.use_pass_z = True
    view_layer.use_pass_object_index = True
    scene.use_nodes = True
    nodes, links = scene.node_tree.nodes, scene.node_tree.links
    nodes.clear()
    layers = nodes.new("CompositorNodeRLayers")
    composite = nodes.new("CompositorNodeComposite")
    links.new(layers.outputs["Image"], composite.inputs["Image"])

    z_image = nodes.new("CompositorNodeImage")
    z_scale = nodes.new("CompositorNodeMath")  # muted (pass-through) for perspective cameras
    z_scale.operation = "MULTIPLY"
    links.new(layers.outputs["Depth"], z_scale.inputs[0])
    links.new(z_image.outputs["Image"], z_scale.inputs[1])
    # Depth is the hands' only (pass index 1 or 2): 0 where nothing is hit (Cycles' background
    # depth, 1e10) and on the ground under a sky.
    is_surface = nodes.new("CompositorNodeMath")
    is_surface.operation = "GREATER_THAN"
    is_surface.inputs[1].default_value = 0.5
    links.new(layers.outputs["IndexOB"], is_surface.inputs[0])
    depth_out = nodes.new("CompositorNodeMath")
    depth_out.operation = "MULTIPLY"
    links.new(z_scale.outputs["Value"], depth_out.inputs[0])
    links.new(is_surface.outputs["Value"], depth_out.inputs[1])
    # IndexOB holds the pass index (0, 1, 2); an 8-bit PNG stores value * 255.
    to_byte = nodes.new("CompositorNodeMath")
    to_byte.operation = "DIVIDE"
    to_byte.inputs[1].default_value = 255.0
    links.new(layers.outputs["IndexOB"], to_byte.inputs[0])

    files = nodes.new("CompositorNodeOutputFile")
    files.file_slots.clear()
    files.file_slots.new("rgb_")
    rgb = files.file_slots["rgb_"]
    rgb.use_node_format = False
    rgb.save_as_render = True  # view transform and white balance, like the render result
    rgb.format.file_format = r["image_format"].upper()  # "png" -> Blender's "PNG"
    # A monochrome rig's image is the grey of the display-referred image, one channel.
    rgb.format.color_mode = "BW" if r["monochrome"] else "RGB"
    rgb.format.color_depth = "8"
    rgb.format.quality = r["jpeg_quality"]
    files.file_slots.new("depth_")
    depth = files.file_slots["depth_"]
    depth.use_node_format = False
    depth.format.file_format = "OPEN_EXR"
    depth.format.color_mode = "BW"
    depth.format.color_depth = "32"
    depth.format.exr_codec = "ZIP"
    files.file_slots.new("mask_")
    mask = files.file_slots["mask_"]
    mask.use_node_format = False
    mask.save_as_render = False  # no view transform: the stored byte is the pass index
    mask.format.file_format = "PNG"
    mask.format.color_mode = "BW"
    mask.format.color_depth = "8"
    image = layers.outputs["Image"]
    if r["motion_blur"] is not None:
        # The image smeared along each pixel's motion (the vector pass, from the meshes'
        # velocities) over the shutter; depth and mask keep the frame's instant.
        view_layer.use_pass_vector = True
        blur = nodes.new("CompositorNodeVecBlur")
        blur.inputs["Samples"].default_value = 32
        blur.inputs["Shutter"].default_value = r["motion_blur"]
        links.new(image, blur.inputs["Image"])
        links.new(layers.outputs["Depth"], blur.inputs["Z"])
        links.new(layers.outputs["Vector"], blur.inputs["Speed"])
        image = blur.outputs["Image"]
    sensor = build_sensor(nodes, links, image, r["monochrome"])
    links.new(sensor["output"], files.inputs[0])
    links.new(depth_out.outputs["Value"], files.inputs[1])
    links.new(to_byte.outputs["Value"], files.inputs[2])
    return {"files": files, "z_image": z_image, "z_scale": z_scale, **sensor}


def build_sensor(nodes, links, image, monochrome):
    """The camera's sensor on the scene-linear image, before the view transform: exposure
    gain, luminance for a monochrome rig, then noise: x + sqrt(shot * max(x, 0) + read) * N,
    N a standard normal per pixel from an image this worker fills from synthgen's seed.
    Mix and Gamma nodes work per channel; at gain 1 and zero variances x passes unchanged."""
    def mix(blend, first, second=None):
        node = nodes.new("CompositorNodeMixRGB")
        node.blend_type = blend
        node.use_clamp = False
        node.inputs["Fac"].default_value = 1.0
        links.new(first, node.inputs[1])
        if second is not None:
            links.new(second, node.inputs[2])
        return node
    exposed = mix("MULTIPLY", image)
    x = exposed.outputs["Image"]
    if monochrome:
        luminance = nodes.new("CompositorNodeRGBToBW")
        links.new(x, luminance.inputs["Image"])
        x = luminance.outputs["Val"]
    signal = mix("LIGHTEN", x)
    signal.inputs[2].default_value = (0.0, 0.0, 0.0, 1.0)
    shot = mix("MULTIPLY", signal.outputs["Image"])
    read = mix("ADD", shot.outputs["Image"])
    sigma = nodes.new("CompositorNodeGamma")
    sigma.inputs["Gamma"].default_value = 0.5
    links.new(read.outputs["Image"], sigma.inputs["Image"])
    normal = nodes.new("CompositorNodeImage")
    scaled = mix("MULTIPLY", sigma.outputs["Image"], normal.outputs["Image"])
    noisy = mix("ADD", x, scaled.outputs["Image"])
    return {"output": noisy.outputs["Image"], "exposure": exposed.inputs[2], "shot": shot.inputs[2],
            "read": read.inputs[2], "normal": normal, "monochrome": monochrome}


def apply_sensor(state, sensor):
    comp = state["compositor"]
    for name, value in (("exposure", sensor["exposure_gain"]), ("shot", sensor["shot_noise"]), ("read", sensor["read_noise"])):
        assign(comp[name], "default_value", [value, value, value, 1.0])


def fill_noise(state, camera, frame_camera, sensor):
    """Points the compositor at this camera's noise image, refilled from the camera's seed
    (one draw per pixel and channel, or per pixel for a monochrome rig); left as it is
    when the frame has no noise."""
    b, comp = frame_camera["blender"], state["compositor"]
    w, h = b["resolution_x"], b["resolution_y"]
    image = camera["noise"]
    if image is None or tuple(image.size) != (w, h):
        if image is not None:
            bpy.data.images.remove(image)
        image = camera["noise"] = bpy.data.images.new(camera["object"].name + "_noise", w, h, float_buffer=True)
        image.colorspace_settings.name = "Non-Color"
    comp["normal"].image = image
    if sensor["shot_noise"] == 0.0 and sensor["read_noise"] == 0.0:
        return
    rng = np.random.default_rng(frame_camera["noise_seed"])
    normal = rng.standard_normal((h, w, 1 if comp["monochrome"] else 3), dtype=np.float32)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[:, :, :3] = normal
    image.pixels.foreach_set(rgba.ravel())
    image.update()


def setup(header, buffers):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    apply_render_settings(scene, header["render"])
    moving = header["render"]["motion_blur"] is not None
    meshes = [build_mesh(scene, spec, i, buffers, moving) for i, spec in enumerate(header["meshes"])]
    clip = header["render"]["clip"]
    cameras = [build_camera(scene, spec, i, buffers, clip)
               for i, spec in enumerate(header["cameras"])]
    world = build_world(scene)
    ground = build_ground(scene)
    scene.frame_set(1)
    return {"scene": scene, "meshes": meshes, "cameras": cameras, **world, **ground,
            "compositor": build_compositor(scene, header["render"])}


# ---------------------------------------------------------------------------------------------
# Render: per frame, update datablocks in place and render every camera
# ---------------------------------------------------------------------------------------------

def update_frame(state, header, buffers):
    scene = state["scene"]
    for i, obj in enumerate(state["meshes"]):
        obj.data.vertices.foreach_set("co", buffers["mesh%d.positions" % i])
        if "mesh%d.velocity" % i in buffers:
            obj.data.attributes["velocity"].data.foreach_set("vector", buffers["mesh%d.velocity" % i])
        obj.data.update()
        apply_skin(obj.data.materials[0], header["skins"][i])
    apply_sensor(state, header["sensor"])
    w, view = header["world"], scene.view_settings
    if w["hdri"] is not None:
        assign(state["env"], "image", load_image(state["env"].image, w["hdri"], "Linear Rec.709"))
    sky = w["sky"]
    assign(state["use_sky"].inputs["Factor"], "default_value", float(sky is not None))
    if sky is not None:
        for name, value in sky.items():
            assign(state["sky"], name, value)
        assign(state["sky"], "sun_rotation", w["rotation_euler"][2])  # turns with the map's spin
    ground = w["ground"]
    assign(state["ground"], "hide_render", ground is None)
    assign(state["ground"], "visible_camera", w["plate"] is None)  # a plate stays the backdrop
    if ground is not None:
        assign(state["ground"], "location", (0.0, 0.0, ground["height"]))
        assign(state["ground_albedo"].outputs["Color"], "default_value", (*ground["albedo"], 1.0))
    assign(state["mapping"].inputs["Rotation"], "default_value", w["rotation_euler"])
    assign(state["background"].inputs["Strength"], "default_value", w["strength"])
    # A greyscale sensor has no white balance (it would tint the grey).
    assign(view, "use_white_balance", not state["compositor"]["monochrome"])
    assign(view, "white_balance_temperature", w["white_balance_temperature"])
    assign(view, "white_balance_tint", w["white_balance_tint"])
    plate = state["plate"]
    assign(state["use_plate"].inputs[1], "default_value", float(w["plate"] is not None))
    if w["plate"] is not None:
        assign(plate, "image", load_image(plate.image, w["plate"], "sRGB"))


def use_camera(state, camera, frame_camera):
    """Points the scene at one camera: pose, resolution, camera data, seed, depth factor."""
    scene, b = state["scene"], frame_camera["blender"]
    obj = camera["object"]
    obj.matrix_world = BLENDER_FROM_WORLD @ mathutils.Matrix(b["matrix_world"])  # rows; a bare list would be columns
    for name, value in b["data"].items():  # bpy property names, "type" first
        assign(obj.data, name, value)
    scene.camera = obj
    assign(scene.render, "resolution_x", b["resolution_x"])
    assign(scene.render, "resolution_y", b["resolution_y"])
    fit_plate(state, b["resolution_x"], b["resolution_y"])
    scene.cycles.seed = frame_camera["seed"]
    comp = state["compositor"]
    comp["z_image"].image = camera["z_from_ray"]
    comp["z_scale"].mute = camera["z_from_ray"] is None


def render_camera(state, frame_camera):
    """Renders the current camera; moves its three files to the paths synthgen chose."""
    scene = state["scene"]
    # The File Output node appends the frame number; it writes into a staging folder beside
    # the destination (same file system), from where each file is renamed into place.
    staging = os.path.join(os.path.dirname(frame_camera["depth"]),
                           ".synthgen-worker-%d" % os.getpid())
    os.makedirs(staging, exist_ok=True)
    files = state["compositor"]["files"]
    files.base_path = staging + os.sep
    start = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    seconds = time.perf_counter() - start
    suffix = "%04d" % scene.frame_current
    # Blender's extension for the format is the one synthgen asked for (.png, .jpg).
    rgb_extension = os.path.splitext(frame_camera["rgb"])[1]
    os.replace(os.path.join(staging, "rgb_" + suffix + rgb_extension), frame_camera["rgb"])
    os.replace(os.path.join(staging, "depth_" + suffix + ".exr"), frame_camera["depth"])
    os.replace(os.path.join(staging, "mask_" + suffix + ".png"), frame_camera["mask"])
    os.rmdir(staging)
    return seconds


# ---------------------------------------------------------------------------------------------
# Outputs: the serve loop and its replies
# ---------------------------------------------------------------------------------------------

def main():
    PROTO_OUT.write(MAGIC)
    _, devices = cycles_devices()
    send({"type": "hello", "protocol": PROTOCOL_VERSION, "pid": os.getpid(),
          "blender_version": bpy.app.version_string, "devices": devices})
    state = None
    while True:
        message = read_message()
        if message is None or message[0]["type"] == "quit":
            return
        header, buffers = message
        try:
            if header["type"] == "setup":
                start = time.perf_counter()
                state = setup(header, buffers)
                send({"type": "ready", "setup_s": time.perf_counter() - start,
                      "rss_bytes": rss_bytes()})
            elif header["type"] == "frame":
                if state is None:
                    raise RuntimeError("frame before setup")
                start = time.perf_counter()
                update_frame(state, header, buffers)
                render_s = []
                for camera, frame_camera in zip(state["cameras"], header["cameras"]):
                    use_camera(state, camera, frame_camera)
                    fill_noise(state, camera, frame_camera, header["sensor"])
                    render_s.append(render_camera(state, frame_camera))
                send({"type": "frame_done", "frame_id": header["frame_id"], "render_s": render_s,
                      "total_s": time.perf_counter() - start, "rss_bytes": rss_bytes()})
            else:
                raise ValueError("unknown message type %r" % header["type"])
        except Exception as error:  # reported to synthgen, which restarts this worker
            traceback.print_exc()
            send({"type": "error", "message": "%s: %s" % (type(error).__name__, error),
                  "traceback": traceback.format_exc()})


main()
