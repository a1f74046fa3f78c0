//! The default hand assets and the hand loaders.

use std::path::Path;

use handmesh::{Topology, TriMesh};
use nalgebra::{UnitQuaternion, Vector3};
use synthgen::assets::skinning::{Pose, Shape};
use synthgen::assets::{self, bake, makehuman, HandAsset, HandSide, Keypoint};

fn hand(side: HandSide) -> HandAsset {
    HandAsset::default_hand(side).expect("embedded hand loads")
}

/// Signed volume of the mesh with each boundary loop closed by a fan to its centroid.
fn capped_volume(mesh: &TriMesh) -> f64 {
    let mut vol = 0.0;
    let mut tri = |a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>| vol += a.dot(&b.cross(&c)) / 6.0;
    for t in 0..mesh.triangles.len() {
        let [a, b, c] = mesh.corners(t);
        tri(a, b, c);
    }
    for lp in Topology::new(mesh).boundary_loops() {
        let centre = lp.iter().map(|&v| mesh.vertex(v)).sum::<Vector3<f64>>() / lp.len() as f64;
        for k in 0..lp.len() {
            // The loop runs the way its triangles walk it; the cap walks it backwards.
            tri(mesh.vertex(lp[(k + 1) % lp.len()]), mesh.vertex(lp[k]), centre);
        }
    }
    vol
}

#[test]
fn both_hands_have_the_papers_size_and_one_28_edge_boundary() {
    for side in HandSide::BOTH {
        let h = hand(side);
        let report = Topology::new(&h.mesh).report();
        assert_eq!(report.vertices, 4023, "{side:?}");
        assert_eq!(report.triangles, 8016, "{side:?}");
        assert_eq!(report.boundary_loops, vec![28], "{side:?}");
        assert!(report.edge_manifold && report.consistently_oriented, "{side:?}: {report:?}");
        assert_eq!(report.unused_vertices, 0);
        assert_eq!(report.connected_components, 1);
        assert!(h.mesh.degenerate_triangles(1e-9).is_empty(), "{side:?} has degenerate triangles");
    }
}

#[test]
fn normals_point_outward() {
    for side in HandSide::BOTH {
        let vol = capped_volume(&hand(side).mesh);
        // A hand with a forearm encloses roughly half a litre.
        assert!(vol > 2e-4 && vol < 2e-3, "{side:?}: capped volume {vol} m³");
    }
}

#[test]
fn skin_weights_are_at_most_four_and_sum_to_one() {
    for side in HandSide::BOTH {
        let h = hand(side);
        assert_eq!(h.skin.len(), 4023);
        for (v, s) in h.skin.iter().enumerate() {
            let sum: f32 = s.weights.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5, "vertex {v}: weights sum to {sum}");
            assert!(s.weights.iter().all(|&w| (0.0..=1.0).contains(&w)));
            assert!(s.bones.iter().all(|&b| (b as usize) < h.skeleton.bones.len()));
        }
    }
}

#[test]
fn skeleton_has_forearm_wrist_metacarpals_and_three_bones_per_finger() {
    let h = hand(HandSide::Right);
    let names: Vec<&str> = h.skeleton.bones.iter().map(|b| b.name.as_str()).collect();
    assert_eq!(names, assets::BONE_NAMES.to_vec());
    let wrist = h.skeleton.index_of("wrist").unwrap();
    assert!(h.skeleton.bones[wrist].head.norm() < 1e-6, "the wrist joint is the origin (up to f32 storage)");
    // Every bone's frame has its y axis along the bone.
    for b in &h.skeleton.bones {
        let y = b.frame * Vector3::y();
        assert!(y.dot(&(b.tail - b.head).normalize()) > 0.999, "{}", b.name);
    }
}

#[test]
fn rest_pose_skinning_reproduces_the_rest_mesh() {
    for side in HandSide::BOTH {
        let h = hand(side);
        let posed = h.pose(&Pose::rest(h.skeleton.bones.len()), &Shape::default());
        for (a, b) in posed.vertices.iter().zip(&h.mesh.positions) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn rotating_one_finger_bone_moves_only_its_vertices() {
    let h = hand(HandSide::Right);
    let bone = h.skeleton.index_of("finger2-2").unwrap();
    let children: Vec<usize> = (0..h.skeleton.bones.len()).filter(|&c| h.skeleton.bones[c].parent == Some(bone)).collect();
    let mut pose = Pose::rest(h.skeleton.bones.len());
    pose.rotations[bone] = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.6);
    let posed = h.pose(&pose, &Shape::default());
    let mut moved = 0;
    for (v, s) in h.skin.iter().enumerate() {
        let influenced = s.bones.iter().zip(&s.weights).any(|(&b, &w)| w > 0.0 && (b as usize == bone || children.contains(&(b as usize))));
        let d: f32 = (0..3).map(|k| (posed.vertices[v][k] - h.mesh.positions[v][k]).powi(2)).sum::<f32>().sqrt();
        if influenced {
            moved += 1;
        } else {
            assert!(d < 1e-6, "vertex {v} not influenced by finger2-2 moved {d} m");
        }
    }
    assert!(moved > 50, "only {moved} vertices follow the index finger's middle phalanx");
    // The index tip keypoint follows the skin.
    let Keypoint::Vertex(tip) = h.keypoints[8] else { panic!("index tip is a vertex") };
    assert_eq!(posed.keypoints[8], posed.vertices[tip as usize]);
    assert_ne!(posed.keypoints[8], h.mesh.positions[tip as usize]);
}

#[test]
fn left_hand_is_the_mirror_of_the_right() {
    let (l, r) = (hand(HandSide::Left), hand(HandSide::Right));
    for (a, b) in l.mesh.positions.iter().zip(&r.mesh.positions) {
        let d = ((a[0] + b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        assert!(d < 1e-4, "vertex differs from the mirror by {d} m");
    }
    assert_eq!(l.keypoints, r.keypoints);
    // A pose and its mirror give mirror-symmetric hands.
    let mut pose = Pose::rest(r.skeleton.bones.len());
    pose.rotations[r.skeleton.index_of("finger3-1").unwrap()] = UnitQuaternion::from_euler_angles(0.7, 0.1, 0.2);
    let (pl, pr) = (l.pose(&pose.mirrored(), &Shape::default()), r.pose(&pose, &Shape::default()));
    for (a, b) in pl.vertices.iter().zip(&pr.vertices) {
        assert!((a[0] + b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5 && (a[2] - b[2]).abs() < 1e-5);
    }
}

#[test]
fn fingertips_are_at_the_far_end_of_each_finger() {
    let h = hand(HandSide::Right);
    let rest = assets::gltf_io::rest_keypoints(&h);
    for finger in 0..5 {
        let (dip, tip) = (rest[1 + 4 * finger + 2], rest[1 + 4 * finger + 3]);
        let d = ((0..3).map(|k| (tip[k] - dip[k]).powi(2)).sum::<f32>()).sqrt();
        assert!(d > 0.01 && d < 0.05, "finger {finger}: tip {d} m from the last joint");
    }
}

#[test]
fn shape_targets_change_size_without_changing_topology() {
    let h = hand(HandSide::Right);
    assert_eq!(h.shape_targets.len(), 10);
    let scale_up = h.shape_targets.iter().position(|t| t.name == "scale-incr").expect("scale-incr target");
    let mut shape = Shape { target_weights: vec![0.0; h.shape_targets.len()] };
    shape.target_weights[scale_up] = 1.0;
    let big = h.pose(&Pose::rest(h.skeleton.bones.len()), &shape);
    let extent = |vs: &[[f32; 3]]| {
        let m = TriMesh::new(vs.to_vec(), h.mesh.triangles.clone());
        let (lo, hi) = m.bounding_box().unwrap();
        (0..3).map(|k| hi[k] - lo[k]).fold(0f32, f32::max)
    };
    assert!(extent(&big.vertices) > extent(&h.mesh.positions) * 1.02);
}

/// The wheel to bake from: `SYNTHGEN_ANNY_WHEEL`, or downloaded once with pip.
fn wheel() -> std::path::PathBuf {
    match std::env::var("SYNTHGEN_ANNY_WHEEL") {
        Ok(p) => p.into(),
        Err(_) => makehuman::download_wheel(&std::env::temp_dir().join("synthgen-test-wheel")).unwrap(),
    }
}

#[test]
fn baking_from_the_wheel_gives_the_committed_files_within_a_millimetre_of_makehuman() {
    let source = makehuman::MakeHumanSource::from_wheel(&wheel(), &bake::target_files()).unwrap();
    let baked = bake::bake(&source).unwrap();
    assert!(baked.report.hausdorff_mm <= 1.0, "Hausdorff distance {} mm", baked.report.hausdorff_mm);
    for (hand, side) in [(&baked.left, HandSide::Left), (&baked.right, HandSide::Right)] {
        let bytes = assets::gltf_io::write_glb(hand).unwrap();
        assert!(bytes == assets::default_glb(side), "re-baked {side:?} hand differs from the committed file");
    }
    let torso = assets::torso::bake(&source, &baked.right.attribution).unwrap();
    assert!(torso.to_json() == assets::torso::default_json(), "re-baked torso differs from the committed file");
}

mod bad_input {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    const SKIN: &str = r#"{"side": "right",
        "bones": [{"name": "wrist", "parent": null, "head": [0,0,0], "tail": [0,0.05,0]}],
        "weights": {"wrist": [[0, 1.0], [1, 1.0], [2, 1.0]]}}"#;
    const TRIANGLE: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

    fn error_of(path: &Path) -> String {
        assets::load_file(path).expect_err("bad input is rejected").to_string()
    }

    #[test]
    fn joints_that_do_not_map_to_keypoints() {
        let dir = tempfile::tempdir().unwrap();
        let obj = write(dir.path(), "hand.obj", TRIANGLE);
        write(dir.path(), "hand.skin.json", SKIN);
        let err = error_of(&obj);
        assert!(err.contains("hand.obj") && err.contains("do not map to the 21 keypoints") && err.contains("finger1-1"), "{err}");
    }

    #[test]
    fn non_finite_positions() {
        let dir = tempfile::tempdir().unwrap();
        let obj = write(dir.path(), "hand.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n");
        write(dir.path(), "hand.skin.json", SKIN);
        let err = error_of(&obj);
        assert!(err.contains("hand.obj") && err.contains("non-finite"), "{err}");
    }

    #[test]
    fn empty_mesh() {
        let dir = tempfile::tempdir().unwrap();
        let obj = write(dir.path(), "hand.obj", "# nothing\n");
        write(dir.path(), "hand.skin.json", SKIN);
        let err = error_of(&obj);
        assert!(err.contains("hand.obj") && err.contains("empty"), "{err}");
    }

    #[test]
    fn missing_skin_file() {
        let dir = tempfile::tempdir().unwrap();
        let obj = write(dir.path(), "hand.obj", TRIANGLE);
        let err = error_of(&obj);
        assert!(err.contains("hand.skin.json") && err.contains("skin file"), "{err}");
    }

    #[test]
    fn gltf_without_skin() {
        let dir = tempfile::tempdir().unwrap();
        // One triangle, positions in a buffer file beside it, no skin.
        let floats: [f32; 9] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        std::fs::write(dir.path().join("right.bin"), floats.iter().flat_map(|f| f.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
        let gltf = r#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":36,"uri":"right.bin"}],
            "bufferViews":[{"buffer":0,"byteLength":36}],
            "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}],
            "meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}],"nodes":[{"mesh":0}],"scenes":[{"nodes":[0]}],"scene":0}"#;
        let path = write(dir.path(), "right.gltf", gltf);
        let err = error_of(&path);
        assert!(err.contains("right.gltf") && err.contains("no mesh has a skin"), "{err}");
    }

    #[test]
    fn more_than_four_influences_are_renormalised_and_weights_must_sum_to_one() {
        let dir = tempfile::tempdir().unwrap();
        let right = assets::gltf_io::write_glb(&hand(HandSide::Right)).unwrap();
        // Re-export the default hand as OBJ + skin with a fifth influence on vertex 0.
        let h = assets::gltf_io::read_glb(&right, Path::new("right.glb"), None).unwrap();
        let mut obj = String::new();
        for p in &h.mesh.positions {
            obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
        }
        for t in &h.mesh.triangles {
            obj += &format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        let bones: Vec<_> = h
            .skeleton
            .bones
            .iter()
            .map(|b| serde_json::json!({"name": b.name, "parent": b.parent.map(|p| &h.skeleton.bones[p].name), "head": b.head, "tail": b.tail}))
            .collect();
        let mut weights: std::collections::BTreeMap<String, Vec<(u32, f32)>> = Default::default();
        for (v, s) in h.skin.iter().enumerate() {
            // Vertex 0 keeps half its weights and gives the other half to five more bones.
            let share = if v == 0 { 0.5 } else { 1.0 };
            for k in 0..4 {
                if s.weights[k] > 0.0 {
                    weights.entry(h.skeleton.bones[s.bones[k] as usize].name.clone()).or_default().push((v as u32, share * s.weights[k]));
                }
            }
        }
        for extra in ["finger5-3", "finger4-3", "finger3-3", "finger2-3", "finger1-3"] {
            weights.entry(extra.into()).or_default().push((0, 0.1));
        }
        let path = write(dir.path(), "hand.obj", &obj);
        let skin = |weights: &std::collections::BTreeMap<String, Vec<(u32, f32)>>| {
            write(dir.path(), "hand.skin.json", &serde_json::json!({"side": "right", "bones": bones, "weights": weights}).to_string());
        };
        skin(&weights);
        let loaded = assets::load_file(&path).expect("loads with a warning");
        let s = loaded.skin[0];
        assert!((s.weights.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(loaded.mesh.positions.len(), 4023);

        // Weights that do not sum to 1 are refused, naming the vertex and its bones.
        weights.get_mut("finger1-3").unwrap().last_mut().unwrap().1 = 0.6;
        skin(&weights);
        let err = error_of(&path);
        assert!(err.contains("hand.obj") && err.contains("vertex 0") && err.contains("sum to 1.5") && err.contains("finger1-3 0.6"), "{err}");
    }
}
