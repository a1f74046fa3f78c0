//! Real Blender renders at tiny sizes: the rendered instance masks and depth agree with the
//! Rust camera models, frames are reproducible, and crashed workers are retried.
//!
//! Blender comes from the same provisioning `synthgen` uses (installing `bpy` 4.5 into the
//! user cache on first use); when that is impossible the tests fail with what to install.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use handmesh::shapes::icosphere;
use handmesh::TriMesh;
use nalgebra::{Isometry3, Point2};
use synthgen::render::camera::blender_camera;
use synthgen::render::{
    Blender, CameraFrame, CameraSetup, FrameRequest, GroundParams, MeshSetup, OutputPaths, PalmLine, PoolConfig, PoolEvent, Provisioner, RenderError,
    RenderPool, RenderSettings, SceneSetup, SensorParams, SkinParams, SkyParams, SleeveParams, SurfaceRegions, Worker, WorkerError, WorldParams,
    DEFAULT_REPLY_TIMEOUT, MASK_LEFT, MASK_RIGHT,
};
use synthgen::rig::{unproject, Camera, CameraSpec, IntrinsicsSpec, PoseSpec};

struct TestBlender {
    blender: Blender,
    script: PathBuf,
    hdri: PathBuf,
}

fn test_blender() -> &'static TestBlender {
    static BLENDER: OnceLock<TestBlender> = OnceLock::new();
    BLENDER.get_or_init(|| {
        fn fail(e: &dyn std::fmt::Display) -> ! {
            panic!("Blender is needed for these tests: {e}")
        }
        let provisioner = Provisioner::new(None).unwrap_or_else(|e| fail(&e));
        let blender = provisioner.provide(&mut |line| eprintln!("{line}")).unwrap_or_else(|e| fail(&e));
        let script = provisioner.worker_script().unwrap_or_else(|e| fail(&e));
        let hdris = blender.probe().and_then(|info| info.studio_hdris()).unwrap_or_else(|e| fail(&e));
        let hdri = hdris.into_iter().find(|p| p.ends_with("forest.exr")).expect("Blender ships forest.exr");
        TestBlender { blender, script, hdri }
    })
}

/// Two spheres standing in for the hands: the left partly in front of the right.
fn spheres() -> [TriMesh; 2] {
    [icosphere([-0.09, 0.02, 0.5], 0.1, 3), icosphere([0.1, -0.03, 0.65], 0.12, 3)]
}

fn camera(name: &str, model: &str, k: [f64; 4], size: [u32; 2], fov_max_deg: Option<f64>, at: [f64; 3]) -> Camera {
    let [fx, fy, cx, cy] = k;
    CameraSpec {
        name: name.into(),
        model: model.into(),
        intrinsics: IntrinsicsSpec { fx, fy, cx, cy, width: size[0], height: size[1], fov_max_deg },
        rig_from_camera: PoseSpec { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: at },
    }
    .validate(0)
    .unwrap()
}

/// A pinhole with an off-centre principal point.
fn pinhole() -> Camera {
    camera("pinhole", "pinhole", [60.0, 60.0, 33.8, 21.8], [64, 48], None, [0.0, 0.0, 0.0])
}

/// A square 180° fisheye close to the spheres, and a 200° elliptical one (64×48: fx = W/fov,
/// fy = H/fov, as Cycles renders it) that sees them near 70° and 90° off its axis.
fn fisheyes() -> [Camera; 2] {
    let square = std::f64::consts::PI;
    let wide = 200f64.to_radians();
    [
        camera("fisheye", "fisheye_equidistant", [96.0 / square, 96.0 / square, 47.5, 47.5], [96, 96], Some(180.0), [0.0, 0.0, 0.25]),
        camera("fisheye_wide", "fisheye_equidistant", [64.0 / wide, 48.0 / wide, 31.5, 23.5], [64, 48], Some(200.0), [-0.3, 0.25, 0.5]),
    ]
}

fn world_from_camera(camera: &Camera) -> Isometry3<f64> {
    *camera.rig_from_camera()
}

fn exact_settings() -> RenderSettings {
    RenderSettings {
        samples: 4,
        adaptive_threshold: None,
        denoise: false,
        filter_width: 0.01,
        max_bounces: 2,
        threads: 2,
        ..RenderSettings::default()
    }
}

fn setup(meshes: &[TriMesh; 2], cameras: &[Camera], render: RenderSettings) -> SceneSetup {
    let mesh = |name: &str, pass_index, mesh: &TriMesh| MeshSetup {
        name: name.into(),
        pass_index,
        triangles: mesh.triangles.clone(),
        corner_uvs: vec![[0.5, 0.5]; 3 * mesh.triangles.len()],
        rest_positions: mesh.positions.clone(),
        regions: plain_regions(mesh),
    };
    SceneSetup {
        render,
        meshes: vec![mesh("hand_left", MASK_LEFT, &meshes[0]), mesh("hand_right", MASK_RIGHT, &meshes[1])],
        cameras: cameras.iter().map(CameraSetup::for_camera).collect(),
    }
}

/// Skin without palm, nails, creases or redness; the arm coordinate is x, so a sleeve with its
/// cuff at 0 covers a mesh's +x half.
fn plain_regions(mesh: &TriMesh) -> SurfaceRegions {
    let zeros = vec![0.0; mesh.positions.len()];
    SurfaceRegions {
        arm: mesh.positions.iter().map(|p| p[0]).collect(),
        nail: zeros.clone(),
        palm: zeros.clone(),
        // Far from the integers where creases are drawn.
        digit: vec![0.5; mesh.positions.len()],
        crease: zeros.clone(),
        flush: zeros.clone(),
        knuckle: zeros.clone(),
        palm_lines: std::array::from_fn(|_| PalmLine { distance: vec![1.0; mesh.positions.len()], gap: vec![1.0; mesh.positions.len()] }),
    }
}

/// A square of `cells × cells` quads facing the camera at depth `z`, `half` metres each side
/// of the optical axis.
fn facing_square(half: f32, z: f32, cells: u32) -> TriMesh {
    let side = cells + 1;
    let positions = (0..side * side)
        .map(|i| {
            let at = |k: u32| -half + 2.0 * half * k as f32 / cells as f32;
            [at(i % side), at(i / side), z]
        })
        .collect();
    let triangles = (0..cells * cells)
        .flat_map(|c| {
            let (x, y) = (c % cells, c / cells);
            let v = y * side + x;
            // Counter-clockwise seen from the camera at the origin (x right, y down).
            [[v, v + side, v + 1], [v + 1, v + side, v + side + 1]]
        })
        .collect();
    TriMesh::new(positions, triangles)
}

fn frame(frame_id: u64, meshes: &[TriMesh; 2], cameras: &[Camera], dir: &Path) -> FrameRequest {
    FrameRequest {
        frame_id,
        positions: meshes.iter().map(|m| m.positions.clone()).collect(),
        velocities: vec![],
        skins: vec![SkinParams::default(), SkinParams::default()],
        world: WorldParams::neutral(test_blender().hdri.clone()),
        sensor: SensorParams::IDEAL,
        cameras: cameras
            .iter()
            .map(|c| CameraFrame {
                blender: blender_camera(c, &world_from_camera(c)).unwrap(),
                seed: 17,
                noise_seed: 18,
                outputs: OutputPaths {
                    rgb: dir.join(format!("{frame_id}_{}.png", c.name())),
                    depth: dir.join(format!("{frame_id}_{}_depth.exr", c.name())),
                    mask: dir.join(format!("{frame_id}_{}_mask.png", c.name())),
                },
            })
            .collect(),
    }
}

/// What the camera should see at each pixel centre, by casting its Rust-unprojected ray
/// against the triangles: (mask value, depth along the camera's z), row-major.
///
/// Written out (Möller–Trumbore, two-sided) rather than taken from a collision library so
/// that the reference depends on nothing but the rig's `unproject`.
fn ray_cast(camera: &Camera, meshes: &[TriMesh; 2]) -> Vec<(u8, f32)> {
    let k = camera.intrinsics();
    let pose = world_from_camera(camera);
    let origin = pose.translation.vector;
    let mut out = Vec::new();
    for v in 0..k.height {
        for u in 0..k.width {
            let Some(ray) = unproject(camera, &Point2::new(f64::from(u), f64::from(v))) else {
                out.push((0, 0.0));
                continue;
            };
            let dir = pose.rotation * ray.into_inner();
            let mut best = (0u8, f64::INFINITY);
            for (hand, mesh) in meshes.iter().enumerate() {
                for t in 0..mesh.triangles.len() {
                    let [a, b, c] = mesh.corners(t);
                    let (e1, e2) = (b - a, c - a);
                    let p = dir.cross(&e2);
                    let det = e1.dot(&p);
                    if det.abs() < 1e-12 {
                        continue;
                    }
                    let s = origin - a;
                    let (bu, q) = (s.dot(&p) / det, s.cross(&e1));
                    let bv = dir.dot(&q) / det;
                    let dist = e2.dot(&q) / det;
                    if bu >= 0.0 && bv >= 0.0 && bu + bv <= 1.0 && dist > 0.0 && dist < best.1 {
                        best = (hand as u8 + 1, dist);
                    }
                }
            }
            out.push(if best.0 == 0 { (0, 0.0) } else { (best.0, (best.1 * ray.z) as f32) });
        }
    }
    out
}

fn read_mask(path: &Path) -> Vec<u8> {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_luma8().into_raw()
}

fn read_depth(path: &Path) -> (usize, usize, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (channel, depth) = dataset_spec::codec::decode_single_channel(&bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(channel, "V", "{}: depth channel", path.display());
    (depth.width as usize, depth.height as usize, depth.metres)
}

fn iou(rendered: &[u8], expected: &[(u8, f32)], label: u8) -> f64 {
    let (mut both, mut either) = (0usize, 0usize);
    for (r, (e, _)) in rendered.iter().zip(expected) {
        let (r, e) = (*r == label, *e == label);
        both += usize::from(r && e);
        either += usize::from(r || e);
    }
    assert!(either >= 30, "label {label} covers only {either} pixels: the test scene is wrong");
    both as f64 / either as f64
}

/// Renders one frame with one worker and compares every camera with the ray-cast reference;
/// returns the smallest IoU over hands and cameras.
fn render_and_compare(cameras: &[Camera], render: RenderSettings, check_depth: bool) -> f64 {
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let meshes = spheres();
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&meshes, cameras, render)).unwrap();
    let request = frame(0, &meshes, cameras, dir.path());
    let done = worker.render(&request).unwrap();
    assert_eq!(done.render_s.len(), cameras.len());
    let mut worst = 1.0f64;
    for (camera, out) in cameras.iter().zip(&request.cameras) {
        let k = camera.intrinsics();
        let expected = ray_cast(camera, &meshes);
        let mask = read_mask(&out.outputs.mask);
        assert_eq!(mask.len(), expected.len(), "{}: mask size", camera.name());
        assert!(mask.iter().all(|&m| m <= MASK_RIGHT), "{}: mask values beyond 0, 1, 2", camera.name());
        for label in [MASK_LEFT, MASK_RIGHT] {
            let value = iou(&mask, &expected, label);
            eprintln!("{}: hand {label}: IoU {value:.4}", camera.name());
            worst = worst.min(value);
        }
        if check_depth {
            let (w, h, depth) = read_depth(&out.outputs.depth);
            assert_eq!((w, h), (k.width as usize, k.height as usize), "{}: depth size", camera.name());
            let (mut agree, mut close) = (0, 0);
            for ((d, (label, z)), m) in depth.iter().zip(&expected).zip(&mask) {
                if *label == 0 && *m == 0 {
                    assert_eq!(*d, 0.0, "{}: background depth", camera.name());
                } else if label == m {
                    agree += 1;
                    close += usize::from((d - z).abs() < 1e-3);
                }
            }
            assert!(close as f64 >= 0.99 * agree as f64, "{}: depth within 1 mm at {close} of {agree} pixels", camera.name());
        }
    }
    worker.shutdown();
    worst
}

#[test]
fn pinhole_mask_and_depth_match_the_rust_camera() {
    let camera = pinhole();
    let worst = render_and_compare(std::slice::from_ref(&camera), exact_settings(), true);
    assert!(worst >= 0.98, "IoU {worst}");
}

#[test]
fn pinhole_depth_at_the_centre_is_the_distance_along_the_axis() {
    // A square facing a centred camera at z = 0.7: every pixel on it has depth 0.7.
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let cameras = [camera("centred", "pinhole", [60.0, 60.0, 31.5, 23.5], [64, 48], None, [0.0, 0.0, 0.0])];
    let square = TriMesh::new(
        vec![[-0.1, -0.1, 0.7], [0.1, -0.1, 0.7], [0.1, 0.1, 0.7], [-0.1, 0.1, 0.7]],
        vec![[0, 2, 1], [0, 3, 2]], // facing −z, towards the camera
    );
    let meshes = [square, icosphere([0.3, 0.0, 0.9], 0.1, 2)];
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&meshes, &cameras, exact_settings())).unwrap();
    let request = frame(0, &meshes, &cameras, dir.path());
    worker.render(&request).unwrap();
    let (w, h, depth) = read_depth(&request.cameras[0].outputs.depth);
    // Pixels (31, 23) to (32, 24) surround the optical axis.
    for (u, v) in [(31, 23), (32, 23), (31, 24), (32, 24)] {
        let z = depth[v * w + u];
        assert!((z - 0.7).abs() < 1e-5, "depth {z} at ({u}, {v}) of {w}×{h}, expected 0.7");
    }
}

#[test]
fn a_sleeve_covers_the_vertices_past_its_cuff() {
    // A square facing the camera, its arm coordinate = x: a green sleeve with the cuff at 0
    // covers its right half (image u > 31.5), the left half stays skin.
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let cameras = [camera("centred", "pinhole", [60.0, 60.0, 31.5, 23.5], [64, 48], None, [0.0, 0.0, 0.0])];
    let square = TriMesh::new(
        vec![[-0.1, -0.1, 0.7], [0.1, -0.1, 0.7], [0.1, 0.1, 0.7], [-0.1, 0.1, 0.7], [0.0, -0.1, 0.7], [0.0, 0.1, 0.7]],
        vec![[0, 5, 4], [0, 3, 5], [4, 2, 1], [4, 5, 2]],
    );
    let meshes = [square, icosphere([0.3, 0.0, 0.9], 0.05, 2)];
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&meshes, &cameras, exact_settings())).unwrap();
    let mut request = frame(0, &meshes, &cameras, dir.path());
    request.skins[0].sleeve = Some(SleeveParams { cuff_m: 0.0, color: [0.02, 0.8, 0.02], roughness: 0.8 });
    // Dim enough that the view transform keeps the colours apart (bright light desaturates).
    request.world.strength = 0.3;
    worker.render(&request).unwrap();
    let rgb = image::open(&request.cameras[0].outputs.rgb).unwrap().to_rgb8();
    let mask = read_mask(&request.cameras[0].outputs.mask);
    let green_share = |columns: std::ops::Range<u32>| {
        let (mut g, mut all) = (0.0, 0.0);
        for v in 0..48 {
            for u in columns.clone() {
                if mask[(v * 64 + u) as usize] == MASK_LEFT {
                    let p = rgb.get_pixel(u, v).0.map(f64::from);
                    g += p[1];
                    all += p[0] + p[1] + p[2];
                }
            }
        }
        g / all
    };
    let (skin, sleeve) = (green_share(10..30), green_share(34..54));
    assert!(sleeve > 0.6 && skin < 0.4, "green share: skin side {skin:.2}, sleeve side {sleeve:.2}");
}

#[test]
fn the_palm_is_paler_and_a_crease_darker_where_the_regions_say() {
    // A square facing the camera: palmar skin on its right half (x > 0), the digit coordinate
    // y / 5 cm with a crease wherever it is an integer (y = 0 lies between image rows 23 and 24).
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let cameras = [camera("centred", "pinhole", [60.0, 60.0, 31.5, 23.5], [64, 48], None, [0.0, 0.0, 0.0])];
    let square = facing_square(0.1, 0.35, 20);
    let mut regions = plain_regions(&square);
    regions.palm = square.positions.iter().map(|p| f32::from(u8::from(p[0] > 0.0))).collect();
    regions.digit = square.positions.iter().map(|p| p[1] / 0.05).collect();
    regions.crease = vec![1.0; square.positions.len()];
    // A palm line down x = 7 cm (column 43.5), none of the other two.
    regions.palm_lines[0] = PalmLine { distance: square.positions.iter().map(|p| p[0] - 0.07).collect(), gap: vec![0.0; square.positions.len()] };
    let meshes = [square, icosphere([0.3, 0.0, 0.9], 0.05, 2)];
    let mut scene = setup(&meshes, &cameras, exact_settings());
    scene.meshes[0].regions = regions;
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&scene).unwrap();
    let mut request = frame(0, &meshes, &cameras, dir.path());
    let skin = &mut request.skins[0];
    (skin.base_color, skin.palm_color, skin.blotch_strength) = ([0.03, 0.02, 0.015], [0.6, 0.45, 0.35], 0.0);
    // Half a digit unit wide (2.5 cm, four pixels); multiplied to a third at its centre line.
    (skin.crease_width, skin.crease_color, skin.palm_line_width) = (0.25, [0.3, 0.3, 0.3], 0.01);
    request.world.strength = 0.3;
    worker.render(&request).unwrap();
    let rgb = image::open(&request.cameras[0].outputs.rgb).unwrap().to_rgb8();
    let mask = read_mask(&request.cameras[0].outputs.mask);
    let brightness = |columns: std::ops::Range<u32>, rows: std::ops::Range<u32>| {
        let (mut sum, mut count) = (0.0, 0);
        for v in rows.clone() {
            for u in columns.clone() {
                if mask[(v * 64 + u) as usize] == MASK_LEFT {
                    sum += rgb.get_pixel(u, v).0.iter().map(|&c| f64::from(c)).sum::<f64>();
                    count += 1;
                }
            }
        }
        assert!(count > 0, "no square pixels in {columns:?} × {rows:?}");
        sum / f64::from(count)
    };
    // Away from the creases (digit coordinate ±0.3 to ±0.5 about 0: rows 19–21 and 26–28).
    let plain_rows = || [19..22, 26..29];
    let plain = |columns: std::ops::Range<u32>| plain_rows().map(|r| brightness(columns.clone(), r)).iter().sum::<f64>() / 2.0;
    let (back, palm) = (plain(10..28), plain(34..40));
    assert!(palm > 2.0 * back, "brightness: back of the hand {back:.1}, palm {palm:.1}");
    let crease = brightness(34..40, 23..25);
    assert!(crease < 0.8 * palm, "brightness on the palm: at the crease {crease:.1}, beside it {palm:.1}");
    let line = plain(43..45);
    assert!(line < 0.8 * palm, "brightness on the palm: on its line {line:.1}, beside it {palm:.1}");
}

#[test]
fn a_background_plate_shows_behind_the_hands_only() {
    // The same frame with and without a green plate: the background turns green, the
    // hands (lit by the same environment map, same seed) stay as they were.
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let plate = dir.path().join("plate.png");
    image::RgbImage::from_pixel(40, 40, image::Rgb([20, 200, 40])).save(&plate).unwrap();
    let meshes = spheres();
    let cameras = [pinhole()];
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&meshes, &cameras, exact_settings())).unwrap();
    let mut images = Vec::new();
    for (id, plate) in [(0, Some(plate)), (1, None), (2, None)] {
        let mut request = frame(id, &meshes, &cameras, dir.path());
        request.world.plate = plate;
        worker.render(&request).unwrap();
        images.push(image::open(&request.cameras[0].outputs.rgb).unwrap().to_rgb8());
    }
    let mask = read_mask(&frame(0, &meshes, &cameras, dir.path()).cameras[0].outputs.mask);
    let mean_difference = |a: &image::RgbImage, b: &image::RgbImage, hands: bool| {
        let pairs: Vec<f64> = a
            .pixels()
            .zip(b.pixels())
            .zip(&mask)
            .filter(|(_, m)| (**m != 0) == hands)
            .map(|((p, q), _)| (0..3).map(|c| (f64::from(p.0[c]) - f64::from(q.0[c])).abs()).sum::<f64>() / 3.0)
            .collect();
        pairs.iter().sum::<f64>() / pairs.len() as f64
    };
    let (background, hands) = (mean_difference(&images[0], &images[1], false), mean_difference(&images[0], &images[1], true));
    assert!(background > 30.0 && hands < 0.1 * background, "mean change with the plate: background {background:.1}, hands {hands:.1}");
    let green = images[0].pixels().zip(&mask).filter(|(p, m)| **m == 0 && p.0[1] > p.0[0] + 40 && p.0[1] > p.0[2] + 40).count();
    assert!(green as f64 > 0.8 * mask.iter().filter(|m| **m == 0).count() as f64, "{green} green background pixels");
    // Taking the plate away again restores the environment map exactly.
    assert!(images[1] == images[2], "renders without the plate differ");
}

#[test]
fn fisheye_masks_and_depth_match_the_rust_camera() {
    let worst = render_and_compare(&fisheyes(), exact_settings(), true);
    assert!(worst >= 0.98, "IoU {worst}");
}

#[test]
fn masks_at_the_default_settings_match_the_rust_cameras() {
    // Default 1.5 px pixel filter, adaptive sampling, denoising: the mask still matches.
    let render = RenderSettings { samples: 8, threads: 2, ..RenderSettings::default() };
    let mut cameras = vec![pinhole()];
    cameras.extend(fisheyes());
    let worst = render_and_compare(&cameras, render, false);
    assert!(worst >= 0.98, "IoU {worst}");
}

#[test]
fn the_same_frame_renders_to_identical_files() {
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let meshes = spheres();
    let cameras = [pinhole()];
    let render = RenderSettings { samples: 8, threads: 2, ..RenderSettings::default() };
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&meshes, &cameras, render)).unwrap();
    let first = frame(1, &meshes, &cameras, dir.path());
    let second = frame(2, &meshes, &cameras, dir.path());
    // A different frame in between, so the second render really re-syncs the scene.
    let moved: [TriMesh; 2] = meshes.clone().map(|m| TriMesh::new(m.positions.iter().map(|p| [p[0], p[1] + 0.05, p[2]]).collect(), m.triangles));
    worker.render(&first).unwrap();
    worker.render(&frame(3, &moved, &cameras, dir.path())).unwrap();
    worker.render(&second).unwrap();
    let (a, b) = (&first.cameras[0].outputs, &second.cameras[0].outputs);
    for (x, y) in [(&a.rgb, &b.rgb), (&a.depth, &b.depth), (&a.mask, &b.mask)] {
        assert!(std::fs::read(x).unwrap() == std::fs::read(y).unwrap(), "{} and {} differ", x.display(), y.display());
    }
    let moved_rgb = dir.path().join("3_pinhole.png");
    assert!(std::fs::read(&moved_rgb).unwrap() != std::fs::read(&a.rgb).unwrap(), "moving the meshes changed nothing");
}

fn kill(pid: u32) {
    let status = std::process::Command::new("kill").args(["-9", &pid.to_string()]).status().unwrap();
    assert!(status.success(), "kill -9 {pid}");
}

fn pool(dir: &Path) -> RenderPool {
    let tb = test_blender();
    let meshes = spheres();
    let config = PoolConfig {
        workers: 1,
        total_threads: 2,
        frames_per_worker: 2,
        max_attempts: 3,
        log_dir: dir.join("logs"),
        reply_timeout: DEFAULT_REPLY_TIMEOUT,
    };
    RenderPool::new(tb.blender.clone(), tb.script.clone(), setup(&meshes, &[pinhole()], exact_settings()), config)
}

#[test]
fn a_crashed_worker_is_replaced_and_its_frame_retried() {
    let dir = tempfile::tempdir().unwrap();
    let pool = pool(dir.path());
    let meshes = spheres();
    let frames: Vec<_> = (0..5).map(|i| frame(i, &meshes, &[pinhole()], dir.path())).collect();
    let (mut killed, mut failures, mut rendered) = (false, Vec::new(), Vec::new());
    let summary = pool
        .render(frames.clone(), |event| match event {
            PoolEvent::WorkerStarted { pid, .. } if !killed => {
                kill(*pid);
                killed = true;
            }
            PoolEvent::FrameFailed { error, .. } => failures.push(error.to_string()),
            PoolEvent::FrameRendered { done, .. } => rendered.push(done.frame_id),
            _ => {}
        })
        .unwrap();
    assert_eq!(rendered, vec![0, 1, 2, 3, 4]);
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(failures[0].contains("signal 9") && failures[0].contains("worker-0.log"), "{}", failures[0]);
    // 1 killed + 1 replacement + recycling after every 2 frames for 5 frames.
    assert_eq!(summary.worker_starts, 4);
    assert_eq!(summary.frames, 5);
    for f in &frames {
        assert!(f.cameras[0].outputs.mask.exists());
    }
}

#[test]
fn a_frame_that_fails_three_times_stops_rendering_and_names_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let pool = pool(dir.path());
    let meshes = spheres();
    let frames = (0..3).map(|i| frame(i, &meshes, &[pinhole()], dir.path()));
    let error = pool
        .render(frames, |event| {
            if let PoolEvent::WorkerStarted { pid, .. } = event {
                kill(*pid);
            }
        })
        .unwrap_err();
    let log = dir.path().join("logs").join("worker-0.log");
    let message = error.to_string();
    assert!(matches!(&error, RenderError::FrameFailed { frame_id: 0, attempts: 3, last: WorkerError::Exited { .. }, .. }), "{message}");
    assert!(message.contains(&log.display().to_string()), "{message}");
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(text.matches("=== synthgen: starting").count(), 3, "{text}");
}

#[test]
fn a_python_error_is_reported_with_its_message() {
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let meshes = spheres();
    let cameras = [pinhole()];
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&meshes, &cameras, exact_settings())).unwrap();
    let mut request = frame(0, &meshes, &cameras, dir.path());
    request.world.hdri = Some(dir.path().join("missing.exr"));
    let error = worker.render(&request).unwrap_err();
    let message = error.to_string();
    assert!(matches!(error, WorkerError::Python { .. }) && message.contains("missing.exr"), "{message}");
}

#[test]
fn a_worker_that_never_answers_is_stopped_after_the_reply_timeout() {
    // A "Blender" that starts and then says nothing at all.
    let dir = tempfile::tempdir().unwrap();
    let program = dir.path().join("silent-blender");
    std::fs::write(&program, "#!/bin/sh\nexec sleep 600\n").unwrap();
    std::fs::set_permissions(&program, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let blender = Blender::Executable { path: program };
    let log = dir.path().join("worker.log");
    let start = std::time::Instant::now();
    let error = Worker::spawn(&blender, Path::new("worker.py"), "test", &log, std::time::Duration::from_secs(2))
        .err()
        .expect("a silent worker must not start");
    assert!(matches!(error, WorkerError::Hung { during: "while starting", .. }), "{error}");
    let message = error.to_string();
    assert!(message.contains("within 2 s") && message.contains(&log.display().to_string()), "{message}");
    assert!(start.elapsed() < std::time::Duration::from_secs(30), "the timeout did not stop the wait");
}

/// Renders `requests` of `meshes` through `cameras[0]` in one worker; returns each request's
/// RGB image, mask and depth file bytes.
fn render_all(render: RenderSettings, requests: &[FrameRequest], dir: &Path) -> Vec<(image::RgbImage, Vec<u8>, Vec<u8>)> {
    let tb = test_blender();
    let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
    worker.setup(&setup(&spheres(), &[pinhole()], render)).unwrap();
    requests
        .iter()
        .map(|request| {
            worker.render(request).unwrap();
            let out = &request.cameras[0].outputs;
            (image::open(&out.rgb).unwrap().to_rgb8(), std::fs::read(&out.mask).unwrap(), std::fs::read(&out.depth).unwrap())
        })
        .collect()
}

/// Mean over pixels and channels of `b − a`, signed and absolute.
fn mean_change(a: &image::RgbImage, b: &image::RgbImage) -> (f64, f64) {
    let d: Vec<f64> = a.as_raw().iter().zip(b.as_raw()).map(|(p, q)| f64::from(*q) - f64::from(*p)).collect();
    (d.iter().sum::<f64>() / d.len() as f64, d.iter().map(|x| x.abs()).sum::<f64>() / d.len() as f64)
}

#[test]
fn exposure_and_sensor_noise_change_the_image_and_not_the_labels() {
    let dir = tempfile::tempdir().unwrap();
    let (meshes, cameras) = (spheres(), [pinhole()]);
    let noisy = SensorParams { exposure_gain: 1.0, shot_noise: 0.01, read_noise: 1e-4 };
    let with = |id, sensor: SensorParams, noise_seed| {
        let mut request = frame(id, &meshes, &cameras, dir.path());
        request.sensor = sensor;
        request.cameras[0].noise_seed = noise_seed;
        request
    };
    let brighter = SensorParams { exposure_gain: 2.0, ..SensorParams::IDEAL };
    let requests = [with(0, SensorParams::IDEAL, 1), with(1, noisy.clone(), 1), with(2, noisy.clone(), 1), with(3, noisy, 2), with(4, brighter, 1)];
    let out = render_all(exact_settings(), &requests, dir.path());
    let ideal = &out[0];
    for (i, (_, mask, depth)) in out.iter().enumerate() {
        assert!(*mask == ideal.1 && *depth == ideal.2, "frame {i}: the sensor changed the mask or the depth");
    }
    let (bias, change) = mean_change(&ideal.0, &out[1].0);
    assert!(change > 2.0 && bias.abs() < 0.25 * change, "noise: mean change {bias:.2}, mean absolute change {change:.2} (8-bit levels)");
    assert!(out[1].0 == out[2].0, "the same noise seed gave different images");
    assert!(out[1].0 != out[3].0, "another noise seed gave the same image");
    let (brightening, _) = mean_change(&ideal.0, &out[4].0);
    assert!(brightening > 10.0, "one stop more exposure brightened by {brightening:.1} levels");
}

#[test]
fn a_monochrome_rig_renders_equal_channels_with_the_same_labels() {
    let dir = tempfile::tempdir().unwrap();
    let (meshes, cameras) = (spheres(), [pinhole()]);
    let mut request = frame(0, &meshes, &cameras, dir.path());
    request.sensor = SensorParams { exposure_gain: 1.0, shot_noise: 0.01, read_noise: 1e-4 };
    let colour = render_all(exact_settings(), std::slice::from_ref(&request), dir.path()).remove(0);
    let grey = render_all(RenderSettings { monochrome: true, ..exact_settings() }, std::slice::from_ref(&request), dir.path()).remove(0);
    let written = image::open(&request.cameras[0].outputs.rgb).unwrap().color();
    assert_eq!(written, image::ColorType::L8, "the worker's monochrome image");
    assert!(grey.1 == colour.1 && grey.2 == colour.2, "monochrome changed the mask or the depth");
    let spread = grey.0.pixels().map(|p| p.0.iter().max().unwrap() - p.0.iter().min().unwrap()).max().unwrap();
    assert!(spread == 0, "a monochrome pixel has channels {spread} levels apart");
    assert!(colour.0.pixels().any(|p| p.0[0] != p.0[2]), "the colour image is grey too");
}

#[test]
fn a_procedural_sky_lights_the_hands_about_as_brightly_as_a_studio_map() {
    let dir = tempfile::tempdir().unwrap();
    let (meshes, cameras) = (spheres(), [pinhole()]);
    let under = |id, sky: Option<SkyParams>| {
        let mut request = frame(id, &meshes, &cameras, dir.path());
        // The sky's strength as the pipeline sets it (environment strength 1), over a ground.
        if sky.is_some() {
            request.world.strength = synthgen::render::look::SKY_STRENGTH as f32;
            request.world.ground = Some(GroundParams { height: -1.5, albedo: [0.2, 0.18, 0.15] });
        }
        request.world.sky = sky;
        request
    };
    let sky = |elevation_deg: f32, dust_density| SkyParams {
        sun_elevation: elevation_deg.to_radians(),
        altitude: 0.0,
        air_density: 1.0,
        dust_density,
        ozone_density: 1.0,
    };
    let requests = [under(0, None), under(1, Some(sky(60.0, 0.0))), under(2, Some(sky(5.0, 4.0))), under(3, None)];
    let out = render_all(exact_settings(), &requests, dir.path());
    let mask = &read_mask(&requests[0].cameras[0].outputs.mask);
    // Mean 8-bit level of each channel over the hands' (or the background's) pixels.
    let mean = |image: &image::RgbImage, hands: bool| -> [f64; 3] {
        let pixels: Vec<_> = image.pixels().zip(mask).filter(|(_, m)| (**m != 0) == hands).map(|(p, _)| p.0).collect();
        std::array::from_fn(|c| pixels.iter().map(|p| f64::from(p[c])).sum::<f64>() / pixels.len() as f64)
    };
    let luma = |rgb: [f64; 3]| (rgb[0] + rgb[1] + rgb[2]) / 3.0;
    for (i, (_, m, d)) in out.iter().enumerate() {
        assert!(*m == out[0].1 && *d == out[0].2, "frame {i}: the sky changed the mask or the depth");
    }
    let map = luma(mean(&out[0].0, true));
    for (i, name) in [(1, "noon"), (2, "hazy dusk")] {
        let ratio = luma(mean(&out[i].0, true)) / map;
        eprintln!("{name} sky: hands {ratio:.2} × as bright as under the studio map (level {map:.0}), background {:?}", mean(&out[i].0, false));
        let expected = if i == 1 { 0.5..2.0 } else { 0.1..2.0 };
        assert!(expected.contains(&ratio), "{name} sky: hands {ratio:.2} × as bright as under the map, expected {expected:?}");
    }
    // The camera looks at the horizon: the blue sky above it, the ground below, as bright as a
    // sunlit ground is and of its warm albedo (a sky turned with its zenith ahead of the
    // headset would fill the frame with blue; without the ground, the sky is black below its
    // horizon). The ground is in neither mask nor depth (above: both as under the map).
    let rows = |image: &image::RgbImage, range: std::ops::Range<u32>| -> [f64; 3] {
        let pixels: Vec<[f64; 3]> = range.flat_map(|y| (0..image.width()).map(move |x| image.get_pixel(x, y).0.map(f64::from))).collect();
        std::array::from_fn(|c| pixels.iter().map(|p| p[c]).sum::<f64>() / pixels.len() as f64)
    };
    let (top, bottom) = (rows(&out[1].0, 0..6), rows(&out[1].0, 42..48));
    eprintln!("noon sky: top rows {top:.0?}, bottom rows (the ground) {bottom:.0?}");
    let (sky_blue, ground_warm) = (top[2] > top[0], bottom[0] > bottom[2]);
    assert!(
        sky_blue && ground_warm && luma(bottom) > 0.2 * luma(top),
        "noon sky: top rows {top:.0?}, bottom rows {bottom:.0?}: expected a blue sky above a lit, warm ground"
    );
    assert!(out[1].0 != out[2].0, "two skies gave the same image");
    assert!(out[3].0 == out[0].0, "the map after a sky renders differently from before it");
}

#[test]
fn motion_blur_smears_the_image_along_the_motion_and_keeps_depth_and_mask() {
    // A bright square facing the camera, before a dark plate, moving sideways at 4 cm a frame:
    // over a one-frame shutter its side edges smear across 60 × 0.04 / 0.35 ≈ 7 pixels, while
    // its bottom edge, along the motion, stays sharp.
    let tb = test_blender();
    let dir = tempfile::tempdir().unwrap();
    let plate = dir.path().join("plate.png");
    image::RgbImage::from_pixel(8, 8, image::Rgb([10, 10, 10])).save(&plate).unwrap();
    let cameras = [camera("centred", "pinhole", [60.0, 60.0, 31.5, 23.5], [64, 48], None, [0.0, 0.0, 0.0])];
    let meshes = [facing_square(0.1, 0.35, 10), icosphere([0.3, 0.0, 0.9], 0.05, 2)];
    let render = |motion_blur: Option<f64>| {
        let settings = RenderSettings { samples: 16, motion_blur, ..exact_settings() };
        let mut worker = Worker::spawn(&tb.blender, &tb.script, "test", &dir.path().join("worker.log"), DEFAULT_REPLY_TIMEOUT).unwrap();
        worker.setup(&setup(&meshes, &cameras, settings)).unwrap();
        let mut request = frame(u64::from(motion_blur.is_some()), &meshes, &cameras, dir.path());
        request.skins[0].base_color = [0.8, 0.8, 0.8];
        request.world.plate = Some(plate.clone());
        if motion_blur.is_some() {
            request.velocities = meshes.iter().zip([[0.04, 0.0, 0.0], [0.0; 3]]).map(|(m, v)| vec![v; m.positions.len()]).collect();
        }
        worker.render(&request).unwrap();
        let out = &request.cameras[0].outputs;
        (image::open(&out.rgb).unwrap().to_luma8(), std::fs::read(&out.mask).unwrap(), std::fs::read(&out.depth).unwrap())
    };
    let (sharp, blurred) = (render(None), render(Some(1.0)));
    assert!(sharp.1 == blurred.1 && sharp.2 == blurred.2, "motion blur changed the mask or the depth");
    // The pixels of a line across an edge that are off the square (mask 0) and yet more than a
    // fifth of the way from the plate's level to the square's: the square's light smeared
    // onto the plate. The left edge lies at column 14.4, the bottom edge at row 40.6.
    let mask = read_mask(&dir.path().join("0_centred_mask.png"));
    let smear = |image: &image::GrayImage, line: &[(u32, u32)]| {
        let level = |(u, v): (u32, u32)| f64::from(image.get_pixel(u, v).0[0]);
        let (low, high) = (level((0, 0)), (26..36).map(|u| level((u, 30))).sum::<f64>() / 10.0);
        line.iter().filter(|&&(u, v)| mask[(v * 64 + u) as usize] == 0 && level((u, v)) > low + 0.2 * (high - low)).count()
    };
    let across_side: Vec<(u32, u32)> = (4..26).map(|u| (u, 30)).collect();
    let across_bottom: Vec<(u32, u32)> = (30..48).map(|v| (24, v)).collect();
    let side = |image: &image::GrayImage| smear(image, &across_side);
    let bottom = |image: &image::GrayImage| smear(image, &across_bottom);
    assert!(side(&sharp.0) == 0 && bottom(&sharp.0) == 0, "the sharp image spills {} and {} pixels", side(&sharp.0), bottom(&sharp.0));
    assert!(side(&blurred.0) >= 2, "the moving edge smears across {} pixels", side(&blurred.0));
    assert!(bottom(&blurred.0) == 0, "the edge along the motion smears across {} pixels", bottom(&blurred.0));
}
