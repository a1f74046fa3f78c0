//! `synthgen stats` on tiny labels-only datasets: its counts against a direct count over the
//! labels, its figure and JSON, and its errors (not a dataset, no index, a damaged shard,
//! labels that are not the generator's).

use std::path::Path;

use dataset_spec::{shard_path, SampleKey, ShardReader, ShardWriter};
use serde_json::Value;
use synthgen::dataset::stats::{dataset_stats, figure, ShardSelection, CONTACT_DISTANCE_M};

use super::util::{members, path_str, sample, synthgen, write_dataset};

/// A labels-only dataset of 24 frames in 3 sequences (no Blender; it takes about a second).
fn labels_only_dataset(out: &Path) {
    let (ok, stdout, stderr) =
        synthgen(&["render", "--labels-only", "--frames", "24", "--sequence-length", "8", "--seed", "3", "--out", path_str(out)]);
    assert!(ok, "render failed: {stdout}{stderr}");
}

/// `synthgen stats ARGS`, which must succeed; returns stdout.
fn stats(args: &[&str]) -> String {
    let (ok, stdout, stderr) = synthgen(&[&["stats"], args].concat());
    assert!(ok, "stats failed: {stdout}{stderr}");
    stdout
}

/// Every sample's `json` labels and `verts.npy`, read straight from the shards.
fn all_labels(root: &Path, sequences: u32) -> Vec<(Value, dataset_spec::HandPoints)> {
    (0..sequences)
        .flat_map(|s| ShardReader::open(&shard_path(root, s)).unwrap().map(|sample| sample.unwrap()))
        .map(|sample| (sample.labels().unwrap(), sample.verts().unwrap()))
        .collect()
}

/// Whether some vertex of one hand lies within `distance` of one of the other's, by brute force.
fn touching(verts: &dataset_spec::HandPoints, distance: f64) -> bool {
    let d2 = (distance * distance) as f32;
    verts[0].iter().any(|a| verts[1].iter().any(|b| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>() < d2))
}

#[test]
fn stats_counts_match_a_direct_count_over_the_labels() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    labels_only_dataset(&root);
    let json: Value = serde_json::from_str(&stats(&[path_str(&root), "--json"])).unwrap();
    let labels = all_labels(&root, 3);
    let frames = labels.len() as u64;
    assert_eq!((json["frames"].as_u64(), json["shards"].as_u64(), frames), (Some(24), Some(3), 24));

    // Per camera, hand and keypoint: visible and in-image counts, and the rates from them.
    let cameras = json["cameras"].as_array().unwrap();
    assert_eq!(cameras.len(), labels[0].0["cameras"].as_array().unwrap().len());
    for (c, camera) in cameras.iter().enumerate() {
        let (width, height) = (camera["width"].as_f64().unwrap(), camera["height"].as_f64().unwrap());
        for h in 0..2 {
            for k in 0..21 {
                let frame_camera = |l: &Value| l["cameras"][c].clone();
                let visible = labels.iter().filter(|(l, _)| frame_camera(l)["keypoints_visible"][h][k] == Value::Bool(true)).count() as u64;
                let in_image = labels
                    .iter()
                    .filter(|(l, _)| {
                        let p = &frame_camera(l)["keypoints_2d"][h][k];
                        p.is_array() && (0.0..width).contains(&p[0].as_f64().unwrap()) && (0.0..height).contains(&p[1].as_f64().unwrap())
                    })
                    .count() as u64;
                assert_eq!(camera["visible"][h][k].as_u64(), Some(visible), "camera {c} hand {h} keypoint {k}");
                assert_eq!(camera["in_image"][h][k].as_u64(), Some(in_image), "camera {c} hand {h} keypoint {k}");
                let rate = json["rates"]["cameras"][c]["visible"][h][k].as_f64().unwrap();
                assert!((rate - visible as f64 / frames as f64).abs() < 1e-12, "camera {c} hand {h} keypoint {k}: {rate}");
            }
            let boxes = labels.iter().filter(|(l, _)| !l["cameras"][c]["bbox"][h].is_null()).count() as u64;
            assert_eq!(camera["bbox_present"][h].as_u64(), Some(boxes));
            // Every projected wrist is in the heat map, outside it, or unprojected: once.
            let wrist = &camera["wrist"][h];
            let binned: u64 = wrist["counts"].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).sum();
            assert_eq!(binned + wrist["outside"].as_u64().unwrap() + wrist["unprojected"].as_u64().unwrap(), frames);
            assert_eq!(binned, camera["in_image"][h][0].as_u64().unwrap(), "the wrist in the image is keypoint 0 in the image");
        }
    }
    // Some keypoints are hidden and some seen: the counts above are not all 0 or all frames.
    let visible: Vec<u64> = cameras[0]["visible"][0].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).collect();
    assert!(visible.iter().any(|&n| n > 0) && visible.iter().any(|&n| n < frames), "{visible:?}");

    // Environments: every configured map listed, the counts those of the labels, summing to the frames.
    let environments = json["scene"]["environments"].as_object().unwrap();
    let configured = &dataset_spec::DatasetManifest::read(&root).unwrap().config["labels"]["scene"]["hdris"];
    let skies = labels.iter().filter(|(l, _)| !l["scene"]["environment"]["sky"].is_null()).count() as u64;
    assert_eq!(environments.len(), configured.as_array().unwrap().len() + usize::from(skies > 0), "{environments:?}");
    assert_eq!(environments.values().map(|n| n.as_u64().unwrap()).sum::<u64>(), frames);
    assert_eq!(environments.get(synthgen::dataset::stats::SKY).map(|n| n.as_u64().unwrap()).unwrap_or(0), skies);
    for (id, n) in environments.iter().filter(|(id, _)| *id != synthgen::dataset::stats::SKY) {
        let direct = labels.iter().filter(|(l, _)| l["scene"]["environment"]["hdri"].as_str() == Some(id)).count() as u64;
        assert_eq!(n.as_u64(), Some(direct), "environment {id}");
    }
    let sleeves = labels.iter().filter(|(l, _)| !l["scene"]["sleeve"].is_null()).count() as u64;
    assert_eq!(json["scene"]["sleeves"].as_u64(), Some(sleeves));
    assert_eq!(json["scene"]["melanin"]["counts"].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).sum::<u64>(), frames);

    // Push and contact: frames with a push, and frames whose hands come within the contact
    // distance (brute force over every vertex pair); this dataset has some of both.
    let pushed = labels.iter().filter(|(l, _)| l["collision_push_m"].as_f64().unwrap() > 0.0).count() as u64;
    let contact = labels.iter().filter(|(_, v)| touching(v, CONTACT_DISTANCE_M)).count() as u64;
    assert_eq!((json["push"]["frames_pushed"].as_u64(), json["contact"]["frames_in_contact"].as_u64()), (Some(pushed), Some(contact)));
    assert!(pushed > 0 && contact > 0, "pushed {pushed}, in contact {contact}: the test would check nothing");

    // Joint angles: one histogram per movable degree of freedom and hand, each of every frame,
    // every label's angle within its limits, the limits those of the pose code.
    let joints = json["joint_angles"].as_array().unwrap();
    assert!(joints.len() > 20, "{} degrees of freedom", joints.len());
    for joint in joints {
        let bone = joint["bone"].as_u64().unwrap() as usize;
        let dof = joint["dof"].as_str().unwrap();
        let limits = synthgen::poses::JOINT_LIMITS[bone];
        let (lo, hi) = match dof {
            "flexion" => limits.flexion,
            "abduction" => limits.abduction,
            _ => limits.twist,
        };
        assert_eq!((joint["limits_deg"][0].as_f64(), joint["limits_deg"][1].as_f64()), (Some(lo), Some(hi)));
        for h in 0..2 {
            let histogram = &joint["hands"][h];
            let total: u64 = histogram["counts"].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).sum::<u64>()
                + histogram["below"].as_u64().unwrap()
                + histogram["above"].as_u64().unwrap();
            assert_eq!(total, frames, "{} {dof}", joint["joint"]);
            let beyond = labels
                .iter()
                .filter(|(l, _)| {
                    let v = l["hands"][h]["joint_angles"][bone][dof].as_f64().unwrap();
                    v < lo - 1e-6 || v > hi + 1e-6
                })
                .count() as u64;
            assert_eq!(joint["beyond_limits"][h].as_u64(), Some(beyond));
        }
    }

    // The figure: a PNG of the size its layout gives, with both hands' colours on it; the
    // text summary says where it went.
    let png = dir.path().join("figures").join("stats.png");
    let stdout = stats(&[path_str(&root), "--out", path_str(&png)]);
    let image = image::open(&png).unwrap().to_rgb8();
    let counted = dataset_stats(&root, &ShardSelection::All, 1, &|| {}).unwrap();
    assert_eq!(image.dimensions(), figure::size(&counted));
    assert!(stdout.contains(&format!("wrote {} ({}×{} px)", png.display(), image.width(), image.height())), "{stdout}");
    assert!(stdout.contains("24 frames in 3 shards, 2 cameras"), "{stdout}");
    for colour in [[60, 140, 255], [255, 140, 40]] {
        let n = image.pixels().filter(|p| p.0 == colour).count();
        assert!(n > 100, "{n} pixels of {colour:?}");
    }
    let leftovers: Vec<_> = std::fs::read_dir(png.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers, ["stats.png"]);
}

#[test]
fn stats_are_the_same_on_one_thread_and_many_and_for_a_split() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    labels_only_dataset(&root);
    let one = stats(&[path_str(&root), "--json", "--threads", "1"]);
    assert_eq!(one, stats(&[path_str(&root), "--json", "--threads", "3"]));

    let (ok, stdout, stderr) = synthgen(&["split", path_str(&root), "--test", "1", "--seed", "1"]);
    assert!(ok, "{stdout}{stderr}");
    let split = dataset_spec::ShardIndex::read(&root.join("splits/test.json")).unwrap();
    let json: Value = serde_json::from_str(&stats(&[path_str(&root), "--json", "--split", "test"])).unwrap();
    assert_eq!((json["shards"].as_u64(), json["frames"].as_u64()), (Some(1), Some(split.total_samples())));
}

#[test]
fn stats_refuses_a_directory_that_is_not_a_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("stats.png");
    let (ok, stdout, stderr) = synthgen(&["stats", path_str(dir.path()), "--out", path_str(&png)]);
    assert!(!ok, "{stdout}");
    assert!(stderr.contains(&format!("{}", dir.path().join("dataset.json").display())), "{stderr}");
    assert!(!png.exists());

    // A dataset without its index: the error says how to make one.
    let root = dir.path().join("data");
    labels_only_dataset(&root);
    std::fs::remove_file(root.join(dataset_spec::INDEX_FILE)).unwrap();
    let (ok, _, stderr) = synthgen(&["stats", path_str(&root), "--out", path_str(&png)]);
    assert!(!ok && stderr.contains("has no shardindex.json; run `synthgen index"), "{stderr}");
    assert!(!png.exists());
}

#[test]
fn stats_names_a_damaged_shard_and_leaves_the_old_figure_alone() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    labels_only_dataset(&root);
    let png = dir.path().join("stats.png");
    std::fs::write(&png, b"the figure of an earlier run").unwrap();
    let path = shard_path(&root, 1);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let (ok, stdout, stderr) = synthgen(&["stats", path_str(&root), "--out", path_str(&png)]);
    assert!(!ok, "{stdout}");
    assert!(stderr.contains("seq-000001.tar") && stderr.contains("truncated"), "{stderr}");
    assert_eq!(std::fs::read(&png).unwrap(), b"the figure of an earlier run");
    let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(files.len(), 2, "{files:?}");
}

#[test]
fn stats_names_the_sample_whose_labels_are_not_the_generators() {
    // The dataset-stage stand-in with only {sequence, frame} as the labels of its first shard.
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    write_dataset(root, 4, 2);
    let mut writer = ShardWriter::create(root, 0, &members()).unwrap();
    for frame in 0..2 {
        let mut partial = sample(SampleKey::new(0, frame).unwrap(), &members());
        partial.set_labels(&serde_json::json!({"sequence": 0, "frame": frame})).unwrap();
        writer.write_sample(&partial).unwrap();
    }
    writer.finish().unwrap();
    let (ok, stdout, stderr) = synthgen(&["index", path_str(root)]);
    assert!(ok, "{stdout}{stderr}");
    let (ok, stdout, stderr) = synthgen(&["stats", path_str(root), "--json"]);
    assert!(!ok && stdout.is_empty(), "{stdout}");
    assert!(stderr.contains("seq-000000.tar, sample s000000f0000, member json"), "{stderr}");
}
