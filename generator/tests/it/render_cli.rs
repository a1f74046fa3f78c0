//! `synthgen render` with pixels, end to end through the binary and a real Blender (the
//! same self-provisioned `bpy` as the other render tests), at tiny sizes: the shards hold
//! every member, masks and depth line up with the labels, every camera of every preset rig
//! (and cameras turned 180°, and a hand file of another vertex count) renders the view of
//! its labels, keypoints labelled visible are seen in the rendered depth, a resumed run
//! rewrites a lost shard byte for byte, and `--plan` measures what a run will take without
//! writing it.

use std::path::Path;
use std::process::Command;

use dataset_spec::{DatasetManifest, FrameLabels, Member, RgbFormat, ShardReader};
use nalgebra::{Point2, Point3};
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use synthgen::labels::visibility::JOINT_DEPTH_TOLERANCE;
use synthgen::rig::{project, unproject, Rig};

/// `synthgen render` of `frames` frames in 2-frame sequences, tiny and noisy, plus `extra` flags.
fn render_command(out: &Path, frames: u32, extra: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_synthgen"));
    command
        .args(["render", "--frames", &frames.to_string(), "--sequence-length", "2", "--samples", "2", "--no-denoise", "--seed", "5"])
        .args(extra)
        .arg("--out")
        .arg(out);
    command
}

/// Four frames, two shards.
fn render(out: &Path, extra: &[&str]) {
    let output = render_command(out, 4, extra).output().unwrap();
    assert!(output.status.success(), "synthgen render failed:\n{}", String::from_utf8_lossy(&output.stderr));
}

fn shard(out: &Path, sequence: u32) -> std::path::PathBuf {
    out.join("shards").join(format!("seq-{sequence:06}.tar"))
}

const STEREO: &[&str] = &["--scale", "0.2"];

#[test]
fn rendered_shards_line_up_with_their_labels_and_resume_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    render(&out, STEREO);
    let leftovers: Vec<_> =
        std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).filter(|n| n.to_string_lossy().starts_with(".render")).collect();
    assert!(leftovers.is_empty(), "scratch directories left behind: {leftovers:?}");
    // The dataset names the Blender that made its pixels, and its settings as given.
    let renderer = DatasetManifest::read(&out).unwrap().renderer.expect("a rendered dataset records its renderer");
    assert!(renderer.blender_version.starts_with("4.5.") && !renderer.blender_build_hash.is_empty(), "{renderer:?}");
    assert_eq!(renderer.denoiser, None, "--no-denoise");
    let manifest = std::fs::read_to_string(out.join("dataset.json")).unwrap();
    assert!(manifest.contains("\"adaptive_threshold\": 0.02,") && manifest.contains("0.005,"), "{manifest}");

    let (mut keypoints, mut vertices, mut near_mask, mut on_mask, mut depth_ok) = (0, 0, 0, 0, 0);
    for sequence in 0..2 {
        let samples: Vec<_> = ShardReader::open(&shard(&out, sequence)).unwrap().map(Result::unwrap).collect();
        assert_eq!(samples.len(), 2);
        for sample in &samples {
            let members: Vec<Member> = sample.members().map(|(m, _)| m).collect();
            assert_eq!(members, Member::full_set(2, RgbFormat::Png));
            let labels: FrameLabels = sample.labels().unwrap();
            let verts = sample.verts().unwrap();
            for (c, cam) in labels.cameras.iter().enumerate() {
                let c = c as u8;
                let (rgb, mask, depth) = (sample.rgb(c).unwrap(), sample.mask(c).unwrap(), sample.depth(c).unwrap());
                assert_eq!(rgb.dimensions(), (cam.width, cam.height));
                assert_eq!((depth.width, depth.height), (cam.width, cam.height));
                // Depth exactly where the mask has a hand.
                for (m, d) in mask.pixels().zip(&depth.metres) {
                    assert_eq!(m.0[0] == 0, *d == 0.0, "mask {} with depth {d}", m.0[0]);
                }
                let at = |[x, y]: [f64; 2]| (x.floor() as i64, y.floor() as i64);
                let mask_at = |x: i64, y: i64| {
                    (x >= 0 && y >= 0 && x < i64::from(cam.width) && y < i64::from(cam.height)).then(|| mask.get_pixel(x as u32, y as u32).0[0])
                };
                // Within a pixel of the hand's own pixels: silhouette points may fall just off them.
                let near_hand = |x: i64, y: i64, h: usize| {
                    (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (x + dx, y + dy))).any(|(x, y)| mask_at(x, y) == Some(h as u8 + 1))
                };
                for h in 0..2 {
                    for k in 0..21 {
                        if !cam.keypoints_visible[h][k] {
                            continue;
                        }
                        // A visible keypoint lies on its own hand's pixels (within a pixel, at this tiny size).
                        let (x, y) = at(cam.keypoints_2d[h][k].unwrap());
                        assert!(near_hand(x, y, h), "frame {} camera {c}: visible keypoint {k} of hand {h} is off its mask", labels.frame);
                        keypoints += 1;
                    }
                    let t = cam.t_cam_world;
                    for (v, p) in verts[h].iter().enumerate() {
                        if !cam.verts_visible[h][v] {
                            continue;
                        }
                        let p = p.map(f64::from);
                        let z = t[2][0] * p[0] + t[2][1] * p[1] + t[2][2] * p[2] + t[2][3];
                        let [u, w] = [0, 1].map(|r| t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3]);
                        let k = cam.k;
                        let (x, y) = at([k[0][0] * u / z + k[0][2], k[1][1] * w / z + k[1][2]]);
                        vertices += 1;
                        near_mask += usize::from(near_hand(x, y, h));
                        if mask_at(x, y) == Some(h as u8 + 1) {
                            on_mask += 1;
                            let d = depth.metres[(y as u32 * cam.width + x as u32) as usize];
                            depth_ok += usize::from((f64::from(d) - z).abs() < 0.01);
                        }
                    }
                }
            }
        }
    }
    eprintln!(
        "{keypoints} visible keypoints on their masks; of {vertices} visible vertices {near_mask} within a pixel of their hand's mask, \
         {on_mask} on it, {depth_ok} of those with depth within 1 cm"
    );
    assert!(keypoints > 50 && vertices > 1000);
    assert!(near_mask as f64 > 0.99 * vertices as f64, "{near_mask} of {vertices}");
    // Where the pixel mixes a finger with what is behind it, depth is the nearer surface's.
    assert!(depth_ok as f64 > 0.8 * on_mask as f64, "{depth_ok} of {on_mask}");

    // The contact sheet: both cameras side by side, one row per frame.
    let sheet = dir.path().join("sheet.png");
    let status =
        Command::new(env!("CARGO_BIN_EXE_synthgen")).arg("preview").arg(&out).arg("--out").arg(&sheet).args(["--frames", "3"]).status().unwrap();
    assert!(status.success());
    let (w, h) = image::image_dimensions(&sheet).unwrap();
    let labels: FrameLabels = ShardReader::open(&shard(&out, 0)).unwrap().next().unwrap().unwrap().labels().unwrap();
    assert_eq!((w, h), (2 * labels.cameras[0].width, 3 * labels.cameras[0].height));
    // Raw, one frame: the first frame's two images as rendered, side by side.
    let raw = dir.path().join("raw.png");
    let status = Command::new(env!("CARGO_BIN_EXE_synthgen"))
        .arg("preview")
        .arg(&out)
        .arg("--out")
        .arg(&raw)
        .args(["--frames", "1", "--raw"])
        .status()
        .unwrap();
    assert!(status.success());
    let raw = image::open(&raw).unwrap().into_rgb8();
    let first = ShardReader::open(&shard(&out, 0)).unwrap().next().unwrap().unwrap();
    for camera in 0..2u8 {
        let rendered = first.rgb(camera).unwrap();
        let tile = image::imageops::crop_imm(&raw, u32::from(camera) * rendered.width(), 0, rendered.width(), rendered.height()).to_image();
        assert!(tile == rendered, "camera {camera}: the raw sheet's tile is not the rendered image");
    }

    // Losing a shard and running the same command again redoes it, byte for byte.
    let before = std::fs::read(shard(&out, 1)).unwrap();
    std::fs::remove_file(shard(&out, 1)).unwrap();
    render(&out, STEREO);
    assert!(std::fs::read(shard(&out, 1)).unwrap() == before, "the re-rendered shard differs");
}

/// Cycles settings outside their ranges are refused by name before Blender starts or
/// anything is written (`--samples 0` used to render).
#[test]
fn render_settings_out_of_range_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    for (flag, expected) in [
        ("--samples=0", "--samples 0: expected 1 to 16777216"),
        ("--samples=16777217", "--samples 16777217"),
        ("--adaptive-threshold=-0.1", "--adaptive-threshold -0.1: expected a noise threshold above 0"),
        ("--adaptive-threshold=NaN", "--adaptive-threshold NaN"),
        ("--workers=0", "--workers"),
        ("--threads=0", "--threads"),
        ("--frames-per-worker=0", "--frames-per-worker"),
        ("--reply-timeout=0", "--reply-timeout"),
        ("--jpeg-quality=0", "--jpeg-quality"),
        ("--exposure-ev=5", "exposure_ev = 5: expected a half-range of stops from 0 to 4"),
        ("--sky-probability=1.5", "sky_probability = 1.5: expected a probability in [0, 1]"),
        ("--motion-blur=1.5", "--motion-blur 1.5: expected a shutter above 0 and at most 1 frame"),
    ] {
        let output = Command::new(env!("CARGO_BIN_EXE_synthgen")).args(["render", "--frames", "2", flag, "--out"]).arg(&out).output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success() && stderr.contains(expected), "{flag}: {stderr}");
        assert!(!out.exists(), "{flag} wrote {}", out.display());
    }
    // Motion blur takes the motion from a frame's neighbours: sequences of one frame have none.
    let output = Command::new(env!("CARGO_BIN_EXE_synthgen"))
        .args(["render", "--frames", "2", "--sequence-length", "1", "--motion-blur", "0.5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("these sequences have one frame"), "{stderr}");
    assert!(!out.exists(), "wrote {}", out.display());
}

/// A damaged environment map in `--hdri-dir` stops the run before its first frame (Blender
/// would render it magenta and exit 0), naming the file, and writes nothing.
#[test]
fn a_damaged_environment_map_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let maps = dir.path().join("maps");
    std::fs::create_dir(&maps).unwrap();
    let pixels = vec![image::Rgb([0.2f32, 0.3, 0.4]); 16 * 8];
    image::codecs::hdr::HdrEncoder::new(std::fs::File::create(maps.join("fine.hdr")).unwrap()).encode(&pixels, 16, 8).unwrap();
    let damaged = maps.join("damaged.exr");
    std::fs::write(&damaged, b"v/1\x01 this is not an OpenEXR file").unwrap();
    assert_refused_before_writing(dir.path(), "--hdri-dir", &damaged, "environment map `maps/damaged`");
}

/// A render given `flag` with the directory of `damaged` fails naming the file (as `what`)
/// and its path, and writes no dataset.
fn assert_refused_before_writing(dir: &Path, flag: &str, damaged: &Path, what: &str) {
    let out = dir.join("data");
    let output = render_command(&out, 2, &["--scale", "0.05", flag, damaged.parent().unwrap().to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(stderr.contains(what) && stderr.contains(&damaged.display().to_string()), "{stderr}");
    assert!(!out.exists(), "wrote {}", out.display());
}

#[test]
fn a_skin_texture_colours_the_hands_and_the_labels_name_it() {
    // A generated albedo map, green everywhere: multiplied into any skin tone, it leaves
    // the hands' pixels greener than red, which no procedural skin is.
    let dir = tempfile::tempdir().unwrap();
    let skins = dir.path().join("skins");
    std::fs::create_dir(&skins).unwrap();
    image::RgbImage::from_pixel(32, 32, image::Rgb([20, 230, 20])).save(skins.join("green.png")).unwrap();
    let out = dir.path().join("data");
    let output = render_command(&out, 2, &["--scale", "0.2", "--skin-texture-dir", skins.to_str().unwrap()]).output().unwrap();
    assert!(output.status.success(), "synthgen render failed:\n{}", String::from_utf8_lossy(&output.stderr));
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(manifest["config"]["labels"]["scene"]["skin_textures"], serde_json::json!(["skins/green"]));
    let (mut red, mut green) = (0.0, 0.0);
    for sample in ShardReader::open(&shard(&out, 0)).unwrap().map(Result::unwrap) {
        let labels: FrameLabels = sample.labels().unwrap();
        assert_eq!(labels.scene.skin.texture.as_deref(), Some("skins/green"));
        for c in 0..labels.cameras.len() as u8 {
            let (rgb, mask) = (sample.rgb(c).unwrap(), sample.mask(c).unwrap());
            for (p, m) in rgb.pixels().zip(mask.pixels()) {
                if m.0[0] == 1 || m.0[0] == 2 {
                    red += f64::from(p.0[0]);
                    green += f64::from(p.0[1]);
                }
            }
        }
    }
    assert!(green > 1.3 * red, "the hands' pixels: red {red}, green {green}");
}

#[test]
fn motion_blur_changes_the_images_and_nothing_else() {
    // The same four frames (two sequences of two) with and without a one-frame shutter: the
    // labels, depth and masks are the frame's instant either way, byte for byte.
    let dir = tempfile::tempdir().unwrap();
    let (sharp, blurred) = (dir.path().join("sharp"), dir.path().join("blurred"));
    render(&sharp, STEREO);
    render(&blurred, &[STEREO, &["--motion-blur", "1"]].concat());
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(blurred.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(manifest["config"]["render"]["motion_blur"], serde_json::json!(1.0));
    let mut images_changed = 0;
    for sequence in 0..2 {
        let pairs = ShardReader::open(&shard(&sharp, sequence)).unwrap().zip(ShardReader::open(&shard(&blurred, sequence)).unwrap());
        for (a, b) in pairs.map(|(a, b)| (a.unwrap(), b.unwrap())) {
            for ((member, x), (other, y)) in a.members().zip(b.members()) {
                assert_eq!(member, other);
                match member {
                    Member::Rgb { .. } => images_changed += usize::from(x != y),
                    _ => assert!(x == y, "{}: {member:?} differs with motion blur", a.key()),
                }
            }
        }
    }
    // Frames move relative to the head in every sequence of two frames.
    assert!(images_changed >= 4, "motion blur changed {images_changed} of 8 images");
}

#[test]
fn a_damaged_skin_texture_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let skins = dir.path().join("skins");
    std::fs::create_dir(&skins).unwrap();
    let damaged = skins.join("torn.png");
    std::fs::write(&damaged, b"\x89PNG\r\n\x1a\n not really").unwrap();
    assert_refused_before_writing(dir.path(), "--skin-texture-dir", &damaged, "skin texture `skins/torn`");
}

/// Which hand (mask value) the ray through each pixel centre meets first, by ray casting
/// the labelled meshes with the rig's own unprojection: the mask the labels predict.
fn rasterise(rig: &Rig, camera: usize, labels: &FrameLabels, verts: &[Vec<[f32; 3]>; 2], faces: &[Vec<[u32; 3]>; 2]) -> Vec<u8> {
    let cam = &labels.cameras[camera];
    let t = cam.t_cam_world;
    let meshes: Vec<parry3d::shape::TriMesh> = (0..2)
        .map(|h| {
            let points = verts[h]
                .iter()
                .map(|p| {
                    let p = p.map(f64::from);
                    let c: [f64; 3] = std::array::from_fn(|r| t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3]);
                    Vector::new(c[0] as f32, c[1] as f32, c[2] as f32)
                })
                .collect();
            parry3d::shape::TriMesh::new(points, faces[h].clone()).unwrap()
        })
        .collect();
    let camera = &rig.cameras()[camera];
    let mut mask = Vec::new();
    for v in 0..cam.height {
        for u in 0..cam.width {
            let Some(d) = unproject(camera, &Point2::new(f64::from(u), f64::from(v))) else {
                mask.push(0);
                continue;
            };
            let ray = Ray::new(Vector::ZERO, Vector::new(d.x as f32, d.y as f32, d.z as f32));
            let hits = meshes.iter().map(|m| m.cast_local_ray(&ray, 100.0, false));
            let nearest = hits.enumerate().filter_map(|(h, t)| t.map(|t| (t, h))).min_by(|a, b| a.0.total_cmp(&b.0));
            mask.push(nearest.map_or(0, |(_, h)| h as u8 + 1));
        }
    }
    mask
}

/// How well one camera's pixels agree with its labels over a rendered dataset.
#[derive(Default)]
struct CameraAgreement {
    /// Smallest IoU of a hand's rendered mask with its rasterised labels, over the views
    /// where either covers more than 20 pixels; `None` when no view of it was that large.
    worst_iou: Option<f64>,
    /// Per visible keypoint whose surroundings show a surface, by how much (m) that surface
    /// lies in front of it (its depth minus the rendered depth there).
    in_front_of_visible: Vec<f64>,
    /// Points inside each hand's cut (its centre, and halfway from it to every fourth vertex
    /// of the rim) that the camera images, and of those how many have a surface rendered at
    /// their pixel no farther than they are: every one, where an arm continues the forearm;
    /// where the cut was open, a camera looking into it saw the inside of the forearm behind.
    cut_points: usize,
    cut_points_covered: usize,
    /// Pixels of the rasterised labels' hands, and of those how many the mask gives an arm.
    hand_pixels: usize,
    hand_pixels_under_arms: usize,
}

/// Renders `frames` frames (2-frame sequences) with `extra` flags and compares every camera's
/// mask with the labels rasterised in Rust and every visible keypoint with the rendered depth
/// (and, with `--monochrome`, that every image is grey). Prints the figures per camera.
fn labels_against_pixels(frames: u32, extra: &[&str]) -> Vec<CameraAgreement> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let output = render_command(&out, frames, extra).output().unwrap();
    assert!(output.status.success(), "synthgen render failed:\n{}", String::from_utf8_lossy(&output.stderr));
    let manifest = DatasetManifest::read(&out).unwrap();
    let rig: Rig = serde_json::from_value(manifest.rig.clone()).unwrap();
    let templates = dataset_spec::Templates::read(&out, &manifest.templates).unwrap();
    let mut cameras: Vec<CameraAgreement> = rig.cameras().iter().map(|_| CameraAgreement::default()).collect();
    let cuts: Vec<Vec<u32>> = (0..2)
        .map(|h| {
            let mesh = handmesh::TriMesh { positions: templates.verts[h].clone(), triangles: templates.faces[h].clone() };
            handmesh::Topology::new(&mesh).boundary_loops().into_iter().next().expect("the hand meshes end in a cut")
        })
        .collect();
    for sequence in 0..manifest.counts.sequences {
        for sample in ShardReader::open(&shard(&out, sequence)).unwrap().map(Result::unwrap) {
            let labels: FrameLabels = sample.labels().unwrap();
            let (verts, joints) = (sample.verts().unwrap(), sample.joints().unwrap());
            for (c, agreement) in cameras.iter_mut().enumerate() {
                if extra.contains(&"--monochrome") {
                    let grey = sample.rgb(c as u8).unwrap().pixels().all(|p| p.0[0] == p.0[1] && p.0[1] == p.0[2]);
                    assert!(grey, "--monochrome: camera {c} of frame {} has a coloured pixel", labels.frame);
                }
                let rendered = sample.mask(c as u8).unwrap().into_raw();
                let expected = rasterise(&rig, c, &labels, &verts, &templates.faces);
                // The arms beyond the cut are not in the labels: where one is rendered (mask 3 or
                // 4) it may hide a hand the rasterised labels show, so those pixels do not count
                // (that the arms hide what the labels say they do, the visibility checks show).
                let pixels = || rendered.iter().zip(&expected).filter(|(r, _)| **r <= 2);
                agreement.hand_pixels += expected.iter().filter(|&&e| e > 0).count();
                agreement.hand_pixels_under_arms += rendered.iter().zip(&expected).filter(|(r, e)| **r > 2 && **e > 0).count();
                for hand in [1u8, 2] {
                    let both = pixels().filter(|(r, e)| **r == hand && **e == hand).count();
                    let either = pixels().filter(|(r, e)| **r == hand || **e == hand).count();
                    if either > 20 {
                        let iou = both as f64 / either as f64;
                        agreement.worst_iou = Some(agreement.worst_iou.map_or(iou, |w| w.min(iou)));
                    }
                }
                let cam = &labels.cameras[c];
                let depth = sample.depth(c as u8).unwrap();
                let t = cam.t_cam_world;
                let to_cam = |p: [f32; 3]| {
                    let p = p.map(f64::from);
                    Point3::from(std::array::from_fn(|r| t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3]))
                };
                for (h, cut) in cuts.iter().enumerate() {
                    let rim: Vec<Point3<f64>> = cut.iter().map(|&v| to_cam(verts[h][v as usize])).collect();
                    let centre = Point3::from(rim.iter().map(|p| p.coords).sum::<nalgebra::Vector3<f64>>() / rim.len() as f64);
                    for point in std::iter::once(centre).chain(rim.iter().step_by(4).map(|p| centre + (p - centre) * 0.5)) {
                        let Some(px) = project(&rig.cameras()[c], &point) else { continue };
                        let (x, y) = (px.x.round(), px.y.round());
                        if x < 0.0 || y < 0.0 || x >= f64::from(cam.width) || y >= f64::from(cam.height) {
                            continue;
                        }
                        let seen = depth.metres[y as usize * cam.width as usize + x as usize];
                        agreement.cut_points += 1;
                        agreement.cut_points_covered += usize::from(seen > 0.0 && f64::from(seen) <= point.z);
                    }
                }
                for h in 0..2 {
                    for k in 0..21 {
                        if !cam.keypoints_visible[h][k] {
                            continue;
                        }
                        // The four pixels whose centres surround the keypoint's projection: the
                        // surface nearest its ray is the farthest of what they show (at these tiny
                        // sizes one pixel's centre can miss a finger that the keypoint's ray hits).
                        let [x, y] = cam.keypoints_2d[h][k].unwrap().map(|x| (x - 0.5).floor() as i64);
                        let around = [(x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)].map(|(u, v)| {
                            let (u, v) = (u.clamp(0, i64::from(cam.width) - 1) as u32, v.clamp(0, i64::from(cam.height) - 1) as u32);
                            depth.metres[(v * cam.width + u) as usize]
                        });
                        let seen = around.into_iter().fold(0f32, f32::max);
                        if seen > 0.0 {
                            let p = joints[h][k].map(f64::from);
                            let z = t[2][0] * p[0] + t[2][1] * p[1] + t[2][2] * p[2] + t[2][3];
                            agreement.in_front_of_visible.push(z - f64::from(seen));
                        }
                    }
                }
            }
        }
    }
    for (camera, agreement) in rig.cameras().iter().zip(&cameras) {
        let mut in_front = agreement.in_front_of_visible.clone();
        in_front.sort_by(f64::total_cmp);
        let over = |mm: f64| in_front.iter().filter(|&&d| d > mm / 1000.0).count();
        eprintln!(
            "{extra:?} {}: worst hand IoU {:?} ({} of {} hand pixels under an arm); {} of {} points in the cuts covered; {} visible keypoints on a surface, {} with > 20 mm, {} > 25 mm, {} > 30 mm in front, largest {:.1} mm",
            camera.name(),
            agreement.worst_iou,
            agreement.hand_pixels_under_arms,
            agreement.hand_pixels,
            agreement.cut_points_covered,
            agreement.cut_points,
            in_front.len(),
            over(20.0),
            over(25.0),
            over(30.0),
            1000.0 * in_front.last().copied().unwrap_or(0.0)
        );
    }
    cameras
}

/// Every camera of a rig renders the view its labels describe: each shows a hand somewhere in
/// the frames, every hand it shows matches the labels' mask (IoU ≥ 0.98), and the keypoints
/// labelled visible are seen: the surface rendered around them lies at most
/// [`JOINT_DEPTH_TOLERANCE`] in front of them, up to 5 mm, for at least 97 % of them (at these
/// tiny sizes a pixel is 5–15 mm wide, so a keypoint at a silhouette can have only nearer
/// surfaces around it; under the old single-crossing rule about 10 % were more than 30 mm behind).
fn assert_every_camera_renders_its_labels(rig: &str, cameras: &[CameraAgreement]) {
    for (c, agreement) in cameras.iter().enumerate() {
        let worst = agreement.worst_iou.unwrap_or_else(|| panic!("{rig}: camera index {c} shows no hand in any frame; the test scene is wrong"));
        assert!(worst >= 0.98, "{rig}: camera index {c} renders another view than its labels: hand mask IoU {worst:.3}");
    }
    // No arm ends in mid-air: wherever a camera images the inside of a cut, skin or sleeve
    // lies in front of it (the arm continues the forearm, or the forearm itself hides it).
    let (cut_points, covered) = cameras.iter().fold((0, 0), |(n, k), c| (n + c.cut_points, k + c.cut_points_covered));
    assert!(cut_points >= 10, "{rig}: only {cut_points} points in the cuts imaged; the test scene is wrong");
    assert_eq!(covered, cut_points, "{rig}: {} of {cut_points} points inside a cut are seen open", cut_points - covered);
    let in_front: Vec<f64> = cameras.iter().flat_map(|c| c.in_front_of_visible.iter().copied()).collect();
    let limit = f64::from(JOINT_DEPTH_TOLERANCE) + 0.005;
    let hidden = in_front.iter().filter(|&&d| d > limit).count();
    assert!(in_front.len() >= 100, "{rig}: only {} visible keypoints on a surface; the test scene is wrong", in_front.len());
    assert!(
        hidden as f64 <= 0.03 * in_front.len() as f64,
        "{rig}: {hidden} of {} keypoints labelled visible have more than {:.0} mm of surface in front of them",
        in_front.len(),
        1000.0 * limit
    );
}

#[test]
fn every_stereo_headset_camera_renders_its_labels() {
    let cameras = labels_against_pixels(4, &["--rig", "stereo-headset", "--scale", "0.2"]);
    assert_every_camera_renders_its_labels("stereo-headset", &cameras);
}

#[test]
fn a_hand_file_of_another_vertex_count_renders_its_labels() {
    // The default right hand decimated to 1500 vertices, the left its mirror image: masks,
    // depth and visibility come from the file's mesh, in Rust and in Blender alike.
    let dir = tempfile::tempdir().unwrap();
    let hand = crate::hand_files::decimated_right_hand(dir.path(), 1500);
    let cameras = labels_against_pixels(4, &["--rig", "stereo-headset", "--scale", "0.2", "--hand-right", hand.to_str().unwrap()]);
    assert_every_camera_renders_its_labels("stereo-headset, a 1500-vertex hand file", &cameras);
}

#[test]
fn every_quad_headset_camera_renders_its_labels() {
    // Greyscale, as a headset's tracking cameras are.
    let cameras = labels_against_pixels(4, &["--rig", "quad-headset", "--scale", "0.15", "--monochrome"]);
    assert_every_camera_renders_its_labels("quad-headset", &cameras);
}

#[test]
fn every_studio_18_camera_renders_its_labels() {
    // Camera index 14 (`cam15`, above the hands) is a 180° rotation from the world frame.
    let cameras = labels_against_pixels(2, &["--rig", "studio-18", "--scale", "0.2"]);
    assert_every_camera_renders_its_labels("studio-18", &cameras);
}

#[test]
fn cameras_turned_180_degrees_render_their_labels() {
    // Static cameras rotated by exactly 180° about the world's x, y and z axes, all looking at
    // the hands: rotations that an iterative fit from the identity cannot recover.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("turned.toml");
    let camera = |name: &str, diagonal: [f64; 3], at: [f64; 3]| {
        let [a, b, c] = diagonal;
        format!(
            "[[cameras]]\nname = \"{name}\"\nmodel = \"pinhole\"\n\
             [cameras.intrinsics]\nfx = 150.0\nfy = 150.0\ncx = 79.5\ncy = 59.5\nwidth = 160\nheight = 120\n\
             [cameras.rig_from_camera]\nrotation = [[{a}, 0.0, 0.0], [0.0, {b}, 0.0], [0.0, 0.0, {c}]]\ntranslation = {at:?}\n"
        )
    };
    let rig = [
        "name = \"turned\"\nmounting = \"static\"\n".to_string(),
        // About x: looking back (−z) from in front of the hands, image up = world up.
        camera("about-x", [1.0, -1.0, -1.0], [0.0, 0.25, 1.2]),
        // About y: looking back, mirrored left to right.
        camera("about-y", [-1.0, 1.0, -1.0], [0.05, 0.2, 1.2]),
        // About z: looking forward from behind the right shoulder (behind the head the torso
        // is in the way), upside down.
        camera("about-z", [-1.0, -1.0, 1.0], [0.3, 0.2, -0.5]),
    ]
    .concat();
    std::fs::write(&file, rig).unwrap();
    let cameras = labels_against_pixels(2, &["--rig", file.to_str().unwrap()]);
    assert_every_camera_renders_its_labels("turned", &cameras);
}

#[test]
fn a_render_killed_midway_resumes_to_the_same_dataset_as_a_clean_run() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, killed) = (dir.path().join("clean"), dir.path().join("killed"));
    let frames = 8; // four shards
    assert!(render_command(&clean, frames, STEREO).status().unwrap().success());

    let mut child = render_command(&killed, frames, STEREO).stderr(std::process::Stdio::null()).spawn().unwrap();
    let start = std::time::Instant::now();
    while !shard(&killed, 0).exists() {
        assert!(start.elapsed().as_secs() < 300, "no shard after 5 minutes");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL: no clean-up of any kind
    child.wait().unwrap();
    assert!(!shard(&killed, 3).exists(), "the run finished before it could be killed");

    let output = render_command(&killed, frames, STEREO).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    for sequence in 0..4 {
        assert!(std::fs::read(shard(&clean, sequence)).unwrap() == std::fs::read(shard(&killed, sequence)).unwrap(), "shard {sequence} differs");
    }
    let leftovers: Vec<_> =
        std::fs::read_dir(&killed).unwrap().map(|e| e.unwrap().file_name()).filter(|n| n.to_string_lossy().starts_with(".render")).collect();
    assert!(leftovers.is_empty(), "scratch directories left behind: {leftovers:?}");
    let temporaries: Vec<_> = std::fs::read_dir(killed.join("shards"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| !n.to_string_lossy().ends_with(".tar"))
        .collect();
    assert!(temporaries.is_empty(), "temporary shards left behind: {temporaries:?}");
}

/// The disk estimate `--plan` prints, bytes ("disk: 1.2 GB (…)").
fn planned_bytes(stdout: &str) -> f64 {
    let line = stdout.lines().find_map(|l| l.strip_prefix("disk: ")).unwrap_or_else(|| panic!("no disk line: {stdout}"));
    let mut words = line.split_whitespace();
    let value: f64 = words.next().unwrap().parse().unwrap();
    let unit = words.next();
    let unit = ["B", "kB", "MB", "GB", "TB", "PB"].iter().position(|u| Some(*u) == unit).expect("a unit");
    value * 1000f64.powi(unit as i32)
}

fn dataset_bytes(out: &Path) -> f64 {
    std::fs::read_dir(out.join("shards")).unwrap().map(|e| e.unwrap().metadata().unwrap().len() as f64).sum()
}

#[test]
fn a_plan_measures_a_warm_up_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let plan = |frames: u32, extra: &[&str]| {
        let output = render_command(&out, frames, &[extra, &["--plan"]].concat()).output().unwrap();
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        assert!(!out.exists(), "--plan wrote {}", out.display());
        String::from_utf8(output.stdout).unwrap()
    };
    let tiny = ["--scale", "0.05"];
    let rendered = plan(1_000_000, &tiny);
    assert!(rendered.contains("1000000 frames in 500000 sequences of 2: 500000 shards"), "{rendered}");
    assert!(rendered.contains("cam1.png") && rendered.contains("of rendering"), "{rendered}");

    // Labels are the same few arrays every frame: the estimate is the dataset's size.
    let labels_only = [&tiny[..], &["--labels-only"]].concat();
    let estimate = planned_bytes(&plan(40, &labels_only));
    let output = render_command(&out, 40, &labels_only).output().unwrap();
    assert!(output.status.success());
    let actual = dataset_bytes(&out);
    assert!((estimate / actual - 1.0).abs() < 0.05, "planned {estimate} bytes, wrote {actual}");
    // Rendered frames differ in what their images compress to, not in kind.
    std::fs::remove_dir_all(&out).unwrap();
    let estimate = planned_bytes(&plan(6, &tiny));
    render(&out, &tiny);
    let actual = dataset_bytes(&out) * 6.0 / 4.0;
    assert!((0.5..2.0).contains(&(estimate / actual)), "planned {estimate} bytes for 6 frames, 4 took {actual} × 4/6");
}
