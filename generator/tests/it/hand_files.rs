//! `synthgen render --hand-left/--hand-right`: a dataset made from a hand file of another
//! vertex count than the default's has that count everywhere (templates, samples,
//! visibility strings), verifies, and records its hands; bad pairs are refused before
//! anything is written. The pixels of such a hand are checked against its labels in
//! `render_cli`, its training in `model_cli`.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dataset_spec::{DatasetManifest, FrameLabels, ShardReader, Templates};
use handmesh::decimate::{decimate, DecimateConfig};
use handmesh::TriMesh;
use nalgebra::Vector3;
use synthgen::assets::{gltf_io, HandAsset, HandSide, Keypoint, ShapeTarget};

/// The default right hand decimated to `vertices` vertices, its skin and shape targets
/// carried over from the vertex each kept one stands for, its UVs from each triangle's
/// origin and its fingertips moved to the nearest kept vertex, written as a `.glb`.
pub fn decimated_right_hand(dir: &Path, vertices: usize) -> PathBuf {
    let hand = HandAsset::default_hand(HandSide::Right).unwrap();
    let positions: Vec<Vector3<f64>> = hand.mesh.positions.iter().map(|p| Vector3::from(p.map(f64::from))).collect();
    let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &hand.mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    // The forearm's cut keeps its loop: only interior edges collapse.
    let boundary = edges.values().filter(|&&c| c == 1).count();
    let config = DecimateConfig { target_vertices: vertices, target_boundary_edges: boundary, ..Default::default() };
    let small = decimate(&positions, &hand.mesh.triangles, &BTreeSet::new(), &config).unwrap();
    let origin = &small.vertex_origin;
    let nearest = |v: u32| {
        let p = positions[v as usize];
        (0..small.positions.len()).min_by(|&a, &b| (small.positions[a] - p).norm().total_cmp(&(small.positions[b] - p).norm())).unwrap() as u32
    };
    let decimated = HandAsset {
        mesh: TriMesh::new(small.positions.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(), small.triangles.clone()),
        corner_uvs: small.triangle_origin.iter().map(|&t| hand.corner_uvs[t as usize]).collect(),
        skin: origin.iter().map(|&v| hand.skin[v as usize].clone()).collect(),
        keypoints: hand.keypoints.map(|k| match k {
            Keypoint::Vertex(v) => Keypoint::Vertex(nearest(v)),
            bone => bone,
        }),
        shape_targets: hand
            .shape_targets
            .iter()
            .map(|t| ShapeTarget {
                name: t.name.clone(),
                vertex_offsets: origin.iter().map(|&v| t.vertex_offsets[v as usize]).collect(),
                head_offsets: t.head_offsets.clone(),
            })
            .collect(),
        ..hand.clone()
    };
    let path = dir.join(format!("right_{vertices}.glb"));
    std::fs::write(&path, gltf_io::write_glb(&decimated).unwrap()).unwrap();
    path
}

fn synthgen(args: &[&str], paths: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).args(paths).output().expect("run synthgen")
}

fn md5_of(path: &Path) -> String {
    use md5::{Digest, Md5};
    format!("{:x}", Md5::digest(std::fs::read(path).unwrap()))
}

#[test]
fn a_hand_file_of_another_vertex_count_makes_a_dataset_of_that_count_that_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let hand = decimated_right_hand(dir.path(), 1500);
    let out = dir.path().join("data");
    let labels_only = ["render", "--labels-only", "--frames", "6", "--sequence-length", "3", "--seed", "2", "--hand-right"];
    let output = synthgen(&labels_only, &[&hand, Path::new("--out"), &out]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    let manifest = DatasetManifest::read(&out).unwrap();
    assert_eq!(manifest.templates.vertices_per_hand, 1500);
    let templates = Templates::read(&out, &manifest.templates).unwrap();
    assert_eq!([templates.verts[0].len(), templates.verts[1].len()], [1500, 1500]);
    // The left hand is the right file's mirror image.
    let mirrored: Vec<[f32; 3]> = templates.verts[1].iter().map(|p| [-p[0], p[1], p[2]]).collect();
    assert_eq!(templates.verts[0], mirrored);
    let hands = &manifest.config["hands"];
    assert_eq!(hands[1]["source"], hand.file_name().unwrap().to_string_lossy().as_ref());
    assert_eq!((hands[1]["mirrored"].as_bool(), hands[1]["vertices"].as_u64()), (Some(false), Some(1500)));
    assert_eq!((hands[0]["side"].as_str(), hands[0]["mirrored"].as_bool()), (Some("left"), Some(true)));
    assert_eq!(hands[1]["md5"].as_str(), Some(md5_of(&hand).as_str()));
    assert_eq!(hands[0]["md5"], hands[1]["md5"]);

    for sequence in 0..2 {
        for sample in ShardReader::open(&out.join(format!("shards/seq-{sequence:06}.tar"))).unwrap() {
            let sample = sample.unwrap();
            let verts = sample.verts().unwrap();
            assert_eq!([verts[0].len(), verts[1].len()], [1500, 1500]);
            let labels: FrameLabels = sample.labels().unwrap();
            for camera in &labels.cameras {
                assert!(camera.verts_visible.iter().all(|v| v.len() == 1500), "frame {}: visibility lists", labels.frame);
                assert!(camera.verts_visible.iter().flatten().any(|&v| v), "frame {}: no vertex visible", labels.frame);
            }
        }
    }
    let verify = synthgen(&["verify"], &[&out]);
    assert!(verify.status.success(), "{}{}", String::from_utf8_lossy(&verify.stdout), String::from_utf8_lossy(&verify.stderr));

    // The same hand resumes from another working directory (another path to the file).
    let elsewhere = Command::new(env!("CARGO_BIN_EXE_synthgen"))
        .current_dir(hand.parent().unwrap())
        .args(&labels_only)
        .arg(hand.file_name().unwrap())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(elsewhere.status.success(), "{}", String::from_utf8_lossy(&elsewhere.stderr));

    // Resuming with the default hands is refused: the dataset names other ones.
    let resumed = synthgen(&labels_only[..8], &[Path::new("--out"), &out]);
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(!resumed.status.success() && stderr.contains("config.hands"), "{stderr}");
}

#[test]
fn hand_pairs_that_cannot_make_a_dataset_are_refused_naming_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let small = decimated_right_hand(dir.path(), 1500);
    let default_right = dir.path().join("default_right.glb");
    std::fs::write(&default_right, gltf_io::write_glb(&HandAsset::default_hand(HandSide::Right).unwrap()).unwrap()).unwrap();
    let out = dir.path().join("data");
    let render = |flags: &[&Path]| {
        let output = synthgen(&["render", "--labels-only", "--frames", "2", "--out"], &[&[out.as_path()], flags].concat());
        assert!(!output.status.success(), "accepted {flags:?}");
        assert!(!out.exists(), "{flags:?}: something was written");
        String::from_utf8_lossy(&output.stderr).into_owned()
    };
    let (left, right) = (Path::new("--hand-left"), Path::new("--hand-right"));

    // Two topologies.
    let mirrored_default = dir.path().join("default_left.glb");
    std::fs::write(&mirrored_default, gltf_io::write_glb(&HandAsset::default_hand(HandSide::Left).unwrap()).unwrap()).unwrap();
    let stderr = render(&[left, &mirrored_default, right, &small]);
    assert!(stderr.contains("default_left.glb") && stderr.contains("right_1500.glb") && stderr.contains("4023 vertices"), "{stderr}");
    // A right hand given as the left.
    let stderr = render(&[left, &default_right]);
    assert!(stderr.contains("default_right.glb") && stderr.contains("is a right hand") && stderr.contains("given as the left"), "{stderr}");
    // A joint map naming a bone the file lacks.
    let map = dir.path().join("map.toml");
    let text: String = synthgen::assets::joint_map::MAKEHUMAN
        .bones
        .iter()
        .map(|(role, bone)| format!("{role} = \"{}\"\n", if *role == "wrist" { "no_such_wrist" } else { bone }))
        .collect();
    std::fs::write(&map, text).unwrap();
    let stderr = render(&[right, &small, Path::new("--joint-map"), &map]);
    assert!(stderr.contains("map.toml") && stderr.contains("no_such_wrist"), "{stderr}");
    // Not a hand.
    let text = dir.path().join("hand.obj");
    std::fs::write(&text, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let stderr = render(&[right, &text]);
    assert!(stderr.contains("hand.skin.json"), "{stderr}");
}
