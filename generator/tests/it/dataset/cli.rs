//! `synthgen index`, `verify` and `split` on tiny datasets, including damaged ones.

use std::path::Path;

use dataset_spec::{shard_path, Member, ShardIndex, INDEX_FILE, SPLITS_DIR};

use super::util::{members, path_str, synthgen, write_dataset, write_shard};

fn index(root: &Path) -> String {
    let (ok, stdout, stderr) = synthgen(&["index", path_str(root)]);
    assert!(ok, "index failed: {stdout}{stderr}");
    stdout
}

/// A clean dataset of 3 sequences (3, 3 and 1 frames), indexed.
fn indexed_dataset(root: &Path) {
    write_dataset(root, 7, 3);
    let stdout = index(root);
    assert!(stdout.contains("shards: 3 of 3 (7 of 7 frames"), "{stdout}");
}

fn verify(root: &Path) -> (bool, String) {
    let (ok, stdout, stderr) = synthgen(&["verify", path_str(root)]);
    (ok, format!("{stdout}{stderr}"))
}

#[test]
fn index_reports_missing_and_verify_passes_a_clean_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    indexed_dataset(root);
    let (ok, out) = verify(root);
    assert!(ok && out.contains("checked 3 shards, 7 samples") && out.contains("OK"), "{out}");

    std::fs::remove_file(shard_path(root, 1)).unwrap();
    let stdout = index(root);
    assert!(stdout.contains("shards: 2 of 3") && stdout.contains("missing sequences (1): 1"), "{stdout}");
    let (ok, stderr_and_out) = {
        let (ok, stdout, stderr) = synthgen(&["index", path_str(root), "--require-complete"]);
        (ok, format!("{stdout}{stderr}"))
    };
    assert!(!ok && stderr_and_out.contains("1 of 3 shards are missing"), "{stderr_and_out}");
    let (ok, out) = verify(root);
    assert!(!ok && out.contains("sequence 1 (seq-000001.tar) is not in shardindex.json"), "{out}");
}

#[test]
fn verify_catches_a_flipped_byte() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    indexed_dataset(root);
    let path = shard_path(root, 2);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[700] ^= 0x01; // inside the first member's data
    std::fs::write(&path, bytes).unwrap();
    let (ok, out) = verify(root);
    assert!(!ok, "{out}");
    assert!(out.contains("seq-000002.tar") && out.contains("md5 is"), "{out}");
    assert!(out.contains("bad shards (1): seq-000002.tar"), "{out}");
}

#[test]
fn verify_catches_a_truncated_shard() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    indexed_dataset(root);
    let path = shard_path(root, 0);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let (ok, out) = verify(root);
    assert!(!ok, "{out}");
    assert!(out.contains("file size is") && out.contains("truncated shard"), "{out}");
    assert!(out.contains("bad shards (1): seq-000000.tar"), "{out}");
}

#[test]
fn verify_catches_a_missing_member_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let plan = write_dataset(root, 7, 3);
    let without_mask: Vec<Member> = members().into_iter().filter(|m| !matches!(m, Member::Mask { .. })).collect();
    write_shard(root, &plan, 1, &without_mask);
    index(root);
    let (ok, out) = verify(root);
    assert!(!ok, "{out}");
    assert!(out.contains("sample s000001f0002, member cam0.mask.png: member is missing"), "{out}");
    assert!(out.contains("bad shards (1): seq-000001.tar"), "{out}");
}

#[test]
fn verify_catches_labels_inconsistent_with_the_template() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let plan = write_dataset(root, 7, 3);
    // Sequence 2 with its vertices in millimetres (the keypoints stay in metres).
    let mut writer = dataset_spec::ShardWriter::create(root, 2, &members()).unwrap();
    let key = dataset_spec::SampleKey::new(2, 0).unwrap();
    let mut sample = super::util::sample(key, &members());
    let verts = sample.verts().unwrap().map(|hand| hand.iter().map(|p| p.map(|c| c * 1000.0)).collect());
    sample.set_verts(&verts).unwrap();
    writer.write_sample(&sample).unwrap();
    writer.finish().unwrap();
    assert_eq!(plan.frames_in(2), Some(1));
    index(root);
    let (ok, out) = verify(root);
    assert!(!ok, "{out}");
    assert!(out.contains("s000002f0000: verts.npy: the left hand is") && out.contains("times the template's size"), "{out}");
    assert!(out.contains("joints.npy: left hand keypoint 0 is"), "{out}");
    assert!(out.contains("bad shards (1): seq-000002.tar"), "{out}");
}

#[test]
fn split_writes_wids_lists_of_whole_sequences() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    write_dataset(root, 40, 5); // 8 sequences
    index(root);
    let (ok, stdout, stderr) = synthgen(&["split", path_str(root), "--test", "0.25", "--seed", "3"]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("train: 6 sequences, 30 frames") && stdout.contains("test:  2 sequences, 10 frames"), "{stdout}");
    let train = ShardIndex::read(&root.join(SPLITS_DIR).join("train.json")).unwrap();
    let test = ShardIndex::read(&root.join(SPLITS_DIR).join("test.json")).unwrap();
    assert!(train.shardlist.iter().all(|e| e.url.starts_with("../shards/")));
    let index = ShardIndex::read(&root.join(INDEX_FILE)).unwrap();
    let mut both: Vec<_> = train.shardlist.iter().chain(&test.shardlist).map(|e| e.sequence().unwrap()).collect();
    both.sort();
    assert_eq!(both, index.shardlist.iter().map(|e| e.sequence().unwrap()).collect::<Vec<_>>());
    let first = std::fs::read(root.join(SPLITS_DIR).join("test.json")).unwrap();
    assert!(synthgen(&["split", path_str(root), "--test", "0.25", "--seed", "3"]).0);
    assert_eq!(std::fs::read(root.join(SPLITS_DIR).join("test.json")).unwrap(), first, "same seed, different split");

    for bad in ["1.0", "0", "9", "x"] {
        let (ok, stdout, stderr) = synthgen(&["split", path_str(root), "--test", bad]);
        assert!(!ok && stderr.contains("bad test split"), "--test {bad}: {stdout}{stderr}");
    }
}
