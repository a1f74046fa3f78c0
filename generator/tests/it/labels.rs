//! The label stage: determinism, joint limits, smoothness (through contacts too), no
//! hand–hand interpenetration, pushes that move whole arms, hands in view, visibility,
//! and the labels-only dataset.

use std::sync::OnceLock;

use dataset_spec::FrameLabels;
use handmesh::penetration::penetrations_into;
use handmesh::{Solid, TriMesh};
use nalgebra::Vector3;
use synthgen::assets::{is_fingertip, HandAsset, HandSide};
use synthgen::body::{self, ArmMesh, Torso};
use synthgen::labels::contact::PUSH_RATE;
use synthgen::labels::visibility::JOINT_DEPTH_TOLERANCE;
use synthgen::labels::{LabelConfig, LabelGenerator, LabelledFrame};
use synthgen::motion::keyframes::{ease, KeyPoseLibrary};
use synthgen::motion::{MotionContext, SequencePlan};
use synthgen::poses::{default_key_poses, KeyPose};
use synthgen::rig::{self, Rig};

struct Fixture {
    assets: [HandAsset; 2],
    library: KeyPoseLibrary,
    rig: Rig,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| Fixture {
        assets: [HandAsset::default_hand(HandSide::Left).unwrap(), HandAsset::default_hand(HandSide::Right).unwrap()],
        library: KeyPoseLibrary::new(&default_key_poses()).unwrap(),
        rig: rig::preset("stereo-headset").unwrap(),
    })
}

fn config(sequence_length: u32) -> LabelConfig {
    let mut c = LabelConfig::default();
    c.motion.sequence_length = sequence_length;
    c.scene.hdris = synthgen::render::HdriLibrary::new(true, &[]).unwrap().ids();
    c
}

fn generator<'a>(seed: u64, config: &'a LabelConfig) -> LabelGenerator<'a> {
    let f = fixture();
    LabelGenerator::new(seed, config, &f.rig, [&f.assets[0], &f.assets[1]], &f.library).unwrap()
}

fn frames(seed: u64, config: &LabelConfig, sequences: std::ops::Range<u32>) -> Vec<LabelledFrame> {
    let g = generator(seed, config);
    sequences.flat_map(|s| g.sequence_frames(s).map(Result::unwrap).collect::<Vec<_>>()).collect()
}

#[test]
fn frames_are_pure_functions_of_seed_sequence_and_frame() {
    let c = config(60);
    let a = frames(11, &c, 3..4);
    let b = frames(11, &c, 3..4);
    assert_eq!(a, b, "two runs give identical frames");
    let g = generator(11, &c);
    for k in [0u32, 1, 9, 10, 33, 59] {
        assert_eq!(g.frame(3, k).unwrap(), a[k as usize], "frame {k} alone equals frame {k} in its sequence");
    }
    let other = generator(12, &c).frame(3, 33).unwrap();
    assert_ne!(other.vertices, a[33].vertices, "another seed gives another frame");
}

#[test]
fn joints_stay_within_limits_and_move_smoothly() {
    let c = config(300);
    let all = frames(5, &c, 0..2);
    let lib = &fixture().library;
    let set = default_key_poses();
    // Largest per-frame change the schedule allows: smoothstep's largest step times the
    // largest angle between two key poses of any bone.
    let p = c.motion.segment_frames;
    let step = (0..p).map(|j| ease(f64::from(j + 1) / f64::from(p)) - ease(f64::from(j) / f64::from(p))).fold(0.0, f64::max);
    let rotations: Vec<_> = set.poses.iter().map(KeyPose::right_hand_rotations).collect();
    let widest = rotations
        .iter()
        .flat_map(|a| rotations.iter().map(move |b| a.iter().zip(b).map(|(x, y)| x.angle_to(y)).fold(0.0, f64::max)))
        .fold(0.0, f64::max);
    let bound = step * widest * 1.02;
    let mut largest = 0f64;
    for pair in all.windows(2) {
        let [a, b] = pair else { unreachable!() };
        let (a, b) = (&a.labels, &b.labels);
        for h in 0..2 {
            let pose = KeyPose { name: "frame".into(), joints: b.hands[h].joint_angles.clone() };
            assert_eq!(pose.limit_violation(), None, "sequence {} frame {} hand {h}", b.sequence, b.frame);
            if a.sequence != b.sequence {
                continue;
            }
            for (qa, qb) in a.hands[h].rotations.iter().zip(&b.hands[h].rotations) {
                let dot = (qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3]).abs().min(1.0);
                largest = largest.max(2.0 * dot.acos());
            }
        }
    }
    assert!(largest <= bound, "largest per-frame joint change {:.2}° exceeds the bound {:.2}°", largest.to_degrees(), bound.to_degrees());
    assert!(largest.to_degrees() < 30.0, "{:.2}°", largest.to_degrees());
    assert_eq!(lib.len(), set.poses.len());
}

fn aabb(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    points
        .iter()
        .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| (std::array::from_fn(|i| lo[i].min(p[i])), std::array::from_fn(|i| hi[i].max(p[i]))))
}

#[test]
fn hands_never_interpenetrate() {
    let c = config(500);
    let all = frames(1, &c, 0..4);
    let f = fixture();
    let (mut checked, mut pushed) = (0, 0);
    for frame in &all {
        if frame.labels.collision_push_m > 0.0 {
            pushed += 1;
        }
        let (a, b) = (aabb(&frame.vertices[0]), aabb(&frame.vertices[1]));
        if (0..3).any(|i| a.1[i] < b.0[i] || b.1[i] < a.0[i]) {
            continue; // Disjoint boxes cannot interpenetrate.
        }
        checked += 1;
        let solid = |h: usize| Solid::new(&TriMesh::new(frame.vertices[h].clone(), f.assets[h].mesh.triangles.clone())).unwrap();
        let (left, right) = (solid(0), solid(1));
        let inside = penetrations_into(&left, &right).len() + penetrations_into(&right, &left).len();
        assert_eq!(inside, 0, "sequence {} frame {}: {inside} vertices inside the other hand", frame.labels.sequence, frame.labels.frame);
    }
    eprintln!("{} frames, {checked} with overlapping boxes checked exactly, {pushed} pushed apart", all.len());
    assert!(pushed >= 30, "the hands should often touch and be pushed apart; only {pushed} of {} frames", all.len());
}

/// The largest distance (m) any vertex of either hand moved between two frames.
fn largest_move(a: &[Vec<[f32; 3]>; 2], b: &[Vec<[f32; 3]>; 2]) -> f64 {
    let distance = |p: &[f32; 3], q: &[f32; 3]| (0..3).map(|i| f64::from(p[i] - q[i]).powi(2)).sum::<f64>().sqrt();
    (0..2).flat_map(|h| a[h].iter().zip(&b[h]).map(move |(p, q)| distance(p, q))).fold(0.0, f64::max)
}

#[test]
fn hands_move_through_their_contacts_as_smoothly_as_without_them() {
    // Seed 2's first sequence: the free hands interpenetrate in about half its frames, by up to
    // 12 cm. Pushed apart frame by frame, its vertices jumped 133 mm between frames where the
    // free motion moves them at most 67 mm.
    let c = config(300);
    let f = fixture();
    let all = frames(2, &c, 0..1);
    let context = MotionContext::new(&c.motion, &f.library, [&f.assets[0], &f.assets[1]]).unwrap();
    let plan = SequencePlan::new(2, 0);
    let free: Vec<[Vec<[f32; 3]>; 2]> = (0..300)
        .map(|k| {
            let states = plan.hands_at(&context, k, &Vector3::zeros());
            std::array::from_fn(|h| f.assets[h].pose(&states[h].pose, &states[h].shape.to_shape(&f.assets[h])).vertices)
        })
        .collect();
    let fastest = |frames: &[[Vec<[f32; 3]>; 2]]| frames.windows(2).map(|w| largest_move(&w[0], &w[1])).fold(0.0, f64::max);
    let labelled: Vec<[Vec<[f32; 3]>; 2]> = all.iter().map(|l| l.vertices.clone()).collect();
    let (free_speed, speed) = (fastest(&free), fastest(&labelled));
    let pushed = all.iter().filter(|l| l.labels.collision_push_m > 0.0).count();
    let change = all.windows(2).map(|w| (w[1].labels.collision_push_m - w[0].labels.collision_push_m).abs()).fold(0.0, f64::max);
    eprintln!(
        "{pushed} of 300 frames pushed; largest vertex move {:.1} mm, without pushes {:.1} mm; push changes by up to {:.1} mm",
        1000.0 * speed,
        1000.0 * free_speed,
        1000.0 * change
    );
    assert!(pushed >= 100, "the hands should touch often in this sequence; {pushed} frames pushed");
    assert!(speed <= free_speed + 0.01, "vertices move up to {:.1} mm between frames, {:.1} mm without pushes", 1000.0 * speed, 1000.0 * free_speed);
    // The push is a sum of separations along fixed axes that change by at most PUSH_RATE each;
    // here no more than two change at once.
    assert!(change <= 2.0 * PUSH_RATE + 1e-9, "the push changes by {:.1} mm between frames", 1000.0 * change);
}

#[test]
fn a_push_moves_each_arm_rigidly_and_both_by_opposite_amounts() {
    // So the forearm keeps pointing at an elbow that the upper arm reaches from the (leaning)
    // shoulder, as in the free motion.
    let c = config(120);
    let f = fixture();
    let context = MotionContext::new(&c.motion, &f.library, [&f.assets[0], &f.assets[1]]).unwrap();
    let plan = SequencePlan::new(2, 0);
    let mut pushed = 0;
    for frame in frames(2, &c, 0..1) {
        let labels = &frame.labels;
        let states = plan.hands_at(&context, labels.frame, &Vector3::zeros());
        let moved: [Vector3<f64>; 2] = std::array::from_fn(|h| {
            let (root, free) = (labels.hands[h].root, states[h].pose.root.to_homogeneous());
            for i in 0..3 {
                for j in 0..3 {
                    assert!((root[i][j] - free[(i, j)]).abs() < 1e-12, "frame {}: the push turned hand {h}", labels.frame);
                }
            }
            Vector3::from_fn(|i, _| root[i][3] - free[(i, 3)])
        });
        assert!((moved[0] + moved[1]).norm() < 1e-12, "frame {}: pushes {:?} are not opposite", labels.frame, moved);
        assert!((2.0 * moved[0].norm() - labels.collision_push_m).abs() < 1e-9, "frame {}", labels.frame);
        pushed += usize::from(labels.collision_push_m > 0.0);
    }
    assert!(pushed > 10, "{pushed} frames pushed");
}

#[test]
fn keypoints_and_hands_are_in_the_stereo_views() {
    let c = config(500);
    let all = frames(2, &c, 0..2);
    let (mut all_keypoints, mut most_vertices, mut visible_keypoints) = (0usize, 0usize, 0usize);
    for frame in &all {
        let mut keypoints_in = true;
        let mut vertices_in = true;
        for (cam, verts_2d) in frame.labels.cameras.iter().zip(&frame.verts_2d) {
            let inside =
                |p: &Option<[f64; 2]>| p.is_some_and(|[x, y]| x >= 0.0 && y >= 0.0 && x <= f64::from(cam.width) && y <= f64::from(cam.height));
            keypoints_in &= cam.keypoints_2d.iter().flatten().all(inside);
            for h in 0..2 {
                let n = verts_2d[h].iter().filter(|p| inside(p)).count();
                vertices_in &= n * 2 > verts_2d[h].len();
                visible_keypoints += cam.keypoints_visible[h].iter().filter(|&&v| v).count();
            }
        }
        all_keypoints += usize::from(keypoints_in);
        most_vertices += usize::from(vertices_in);
    }
    let n = all.len() as f64;
    let (kp, mv) = (all_keypoints as f64 / n, most_vertices as f64 / n);
    let vis = visible_keypoints as f64 / (n * 2.0 * 42.0);
    eprintln!(
        "all 42 keypoints in both views: {:.1}% of frames; over half of each hand's vertices in both views: {:.1}%; keypoints visible: {:.1}%",
        100.0 * kp,
        100.0 * mv,
        100.0 * vis
    );
    assert!(kp >= 0.9, "all keypoints in both views in only {:.1}% of frames", 100.0 * kp);
    assert!(mv >= 0.9, "most of both hands in both views in only {:.1}% of frames", 100.0 * mv);
    assert!(vis > 0.3 && vis < 0.95, "visible keypoint fraction {vis:.3} is implausible for two hands with self-occlusion");
}

#[test]
fn visibility_matches_brute_force_ray_casting() {
    let c = config(40);
    let g = generator(3, &c);
    let f = fixture();
    for k in [0u32, 17, 39] {
        let frame = g.frame(0, k).unwrap();
        for (ci, (cam, verts_2d)) in frame.labels.cameras.iter().zip(&frame.verts_2d).enumerate() {
            let t = cam.t_cam_world;
            let to_cam = |p: &[f32; 3]| -> [f64; 3] {
                let p = p.map(f64::from);
                std::array::from_fn(|r| t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3])
            };
            // Both hands, then the arms beyond their cuts (surfaces 2 and 3) and the torso
            // (surface 4), which hide them too.
            let arms = f.assets.each_ref().map(|asset| ArmMesh::new(asset).expect("the default hands end in a cut"));
            let torso = Torso::between([true, true]).unwrap();
            let torso_vertices = frame.torso.as_ref().expect("the default hands have a torso between them");
            let (vertices, arm_vertices, to_cam) = (&frame.vertices, &frame.arms, &to_cam);
            let hands = (0..2).flat_map(|h| {
                f.assets[h].mesh.triangles.iter().enumerate().map(move |(i, tri)| (h, i, tri.map(|v| to_cam(&vertices[h][v as usize]))))
            });
            let beyond = (0..2).flat_map(|h| {
                arms[h].triangles().iter().enumerate().map(move |(i, tri)| (2 + h, i, tri.map(|v| to_cam(&arm_vertices[h][v as usize]))))
            });
            let trunk = torso.triangles().iter().enumerate().map(|(i, tri)| (4, i, tri.map(|v| to_cam(&torso_vertices[v as usize]))));
            let tris: Vec<(usize, usize, [[f64; 3]; 3])> = hands.chain(beyond).chain(trunk).collect();
            let mut disagree = 0;
            let mut tested = 0;
            for h in 0..2 {
                for v in (0..frame.vertices[h].len()).step_by(13) {
                    let Some([x, y]) = verts_2d[h][v] else { continue };
                    if !(x >= 0.0 && y >= 0.0 && x <= f64::from(cam.width) && y <= f64::from(cam.height)) {
                        assert!(!cam.verts_visible[h][v]);
                        continue;
                    }
                    let p = to_cam(&frame.vertices[h][v]);
                    let len = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    let own = |i: usize| f.assets[h].mesh.triangles[i].contains(&(v as u32));
                    let blocked = tris.iter().any(|&(th, i, tri)| !(th == h && own(i)) && hit(p, tri).is_some_and(|s| s < 1.0 - 1e-3 / len));
                    tested += 1;
                    disagree += usize::from(blocked == cam.verts_visible[h][v]);
                }
            }
            // f32 against f64 ray tests may differ for rays that graze an edge.
            assert!(disagree * 200 <= tested, "frame {k} camera {ci}: {disagree} of {tested} vertices disagree with brute force");

            // Joints: seen when the segment to them enters the skin exactly once, within the tolerance.
            let (mut joints, mut joints_disagree) = (0, 0);
            for h in 0..2 {
                for j in (0..21).filter(|&j| !is_fingertip(j)) {
                    let Some([x, y]) = cam.keypoints_2d[h][j] else { continue };
                    if !(x >= 0.0 && y >= 0.0 && x <= f64::from(cam.width) && y <= f64::from(cam.height)) {
                        continue;
                    }
                    let p = to_cam(&frame.keypoints[h][j]);
                    let len = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    let crossings: Vec<f64> = tris.iter().filter_map(|&(_, _, tri)| hit(p, tri).filter(|&s| s < 1.0)).collect();
                    let seen = matches!(crossings[..], [s] if (1.0 - s) * len <= f64::from(JOINT_DEPTH_TOLERANCE));
                    joints += 1;
                    joints_disagree += usize::from(seen != cam.keypoints_visible[h][j]);
                }
            }
            assert!(joints >= 20 && joints_disagree <= 1, "frame {k} camera {ci}: {joints_disagree} of {joints} joints disagree with brute force");
        }
    }
}

/// No arm ends in mid-air at its shoulder: the tube's end (every vertex within 6 cm of its
/// shoulder joint: the dome and the top of the upper arm) lies inside the torso, whose stub of
/// that arm turns with it, in every frame of many sequences.
#[test]
fn each_arm_ends_inside_the_torso_whatever_its_pose() {
    let c = config(30);
    let torso = Torso::between([true, true]).unwrap();
    let (mut ends, mut inside) = (0, 0);
    // Frames without a collision push, whose shoulders are where the arm model puts them.
    for frame in frames(21, &c, 0..12).into_iter().filter(|f| f.labels.collision_push_m == 0.0) {
        let mesh = TriMesh { positions: frame.torso.clone().unwrap(), triangles: torso.triangles().to_vec() };
        let solid = Solid::new(&mesh).unwrap();
        for (h, side) in HandSide::BOTH.into_iter().enumerate() {
            let shoulder = body::shoulder(side, &Vector3::zeros());
            for p in frame.arms[h].iter().map(|p| Vector3::from(p.map(f64::from))).filter(|p| (p - shoulder).norm() < 0.06) {
                ends += 1;
                inside += usize::from(solid.contains(p));
            }
        }
    }
    assert!(ends > 1000, "only {ends} arm vertices near the shoulders");
    assert_eq!(inside, ends, "{} of {ends} vertices of the arms' ends lie outside the torso", ends - inside);
}

/// Möller–Trumbore from the origin along `d` (f64 reference).
fn hit(d: [f64; 3], [a, b, c]: [[f64; 3]; 3]) -> Option<f64> {
    let sub = |x: [f64; 3], y: [f64; 3]| [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let cross = |x: [f64; 3], y: [f64; 3]| [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]];
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (e1, e2) = (sub(b, a), sub(c, a));
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-15 {
        return None;
    }
    let s = [-a[0], -a[1], -a[2]];
    let u = dot(s, p) / det;
    let q = cross(s, e1);
    let v = dot(d, q) / det;
    let t = dot(e2, q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some(t)
}

#[test]
fn labels_only_render_writes_a_readable_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_synthgen"))
        .args(["render", "--labels-only", "--frames", "30", "--sequence-length", "20", "--seed", "9", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let manifest = dataset_spec::DatasetManifest::read(&out).unwrap();
    assert_eq!((manifest.seed, manifest.counts.sequences, manifest.counts.frames), (9, 2, 30));
    let c = config(20);
    let g = generator(9, &c);
    for (sequence, frames) in [(0u32, 20usize), (1, 10)] {
        let mut reader = dataset_spec::ShardReader::open(&dataset_spec::shard_path(&out, sequence)).unwrap();
        let samples: Vec<_> = reader.by_ref().map(Result::unwrap).collect();
        assert_eq!(samples.len(), frames);
        for k in [0, frames - 1] {
            let sample = &samples[k];
            let expected = g.frame(sequence, k as u32).unwrap();
            assert_eq!(sample.verts().unwrap(), expected.vertices);
            assert_eq!(sample.joints().unwrap(), expected.keypoints.map(|h| h.to_vec()));
            let labels: FrameLabels = sample.labels().unwrap();
            assert_eq!((labels.sequence, labels.frame), (sequence, k as u32));
            assert_eq!(labels.hands[1].key_poses, expected.labels.hands[1].key_poses);
            for (a, b) in labels.cameras.iter().zip(&expected.labels.cameras) {
                assert_eq!((&a.verts_visible, &a.keypoints_visible, &a.name), (&b.verts_visible, &b.keypoints_visible, &b.name));
            }
            // Every field, through the same JSON parser (serde_json may round floats by an ulp on parsing).
            let stored: serde_json::Value = sample.labels().unwrap();
            let expected_json = dataset_spec::codec::encode_labels(&expected.labels).unwrap();
            assert_eq!(stored, dataset_spec::codec::decode_labels::<serde_json::Value>(&expected_json).unwrap());
        }
        reader.finish().unwrap();
    }
}

#[test]
fn the_task_that_completes_a_dataset_indexes_it_and_the_others_say_what_is_left() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let task = |index: &str| {
        let output = std::process::Command::new(env!("CARGO_BIN_EXE_synthgen"))
            .args(["render", "--labels-only", "--frames", "30", "--sequence-length", "10", "--shard-count", "2", "--shard-index", index, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        assert!(output.status.success(), "{stderr}");
        stderr
    };
    let index_file = out.join(dataset_spec::INDEX_FILE);
    let first = task("0");
    let card_file = out.join(dataset_spec::CARD_FILE);
    assert!(!index_file.exists() && !card_file.exists(), "a task that leaves shards to others must not index");
    assert!(first.contains("of 3 shards are present") && first.contains("synthgen index"), "{first}");
    let last = task("1");
    assert!(last.contains("every shard is present: wrote"), "{last}");
    let index = dataset_spec::ShardIndex::read(&index_file).unwrap();
    let report = dataset_spec::build_index(&out, &dataset_spec::DatasetManifest::read(&out).unwrap().counts).unwrap();
    assert_eq!(index, report.index, "the render's index is the one `synthgen index` would write");
    assert_eq!(index.shardlist.len(), 3);
    let card = std::fs::read_to_string(&card_file).unwrap();
    let shards: Vec<&str> = index.shardlist.iter().map(|entry| entry.url.as_str()).collect();
    assert!(card.starts_with("---\n") && shards.iter().all(|url| card.contains(&format!("\"{url}\""))), "the card names every shard:\n{card}");
}
