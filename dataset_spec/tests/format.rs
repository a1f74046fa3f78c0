//! The format end to end: shards written by the writer read back identical, are
//! byte-reproducible, are never left looking complete by an interrupted write, and every
//! kind of damage is reported naming the shard, key and member.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use common::{key, Layout, TINY};
use dataset_spec::verify::{check_sample, verify_shard};
use dataset_spec::{
    build_index, remove_temporaries, shard_path, write_split, Counts, DatasetManifest, ErrorKind, Member, RgbFormat, Sample, ShardIndex, ShardReader,
    ShardWriter, Templates, DEFAULT_VERTS_PER_HAND, INDEX_FILE, JOINTS_PER_HAND, SPEC_VERSION,
};

fn md5_of(path: &Path) -> String {
    use md5::{Digest, Md5};
    format!("{:x}", Md5::digest(std::fs::read(path).unwrap()))
}

fn shard_dir_names(root: &Path) -> Vec<String> {
    let mut names: Vec<String> =
        std::fs::read_dir(root.join("shards")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    names
}

#[test]
fn round_trip_gives_back_every_byte_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let layout = Layout { format: RgbFormat::Jpeg, ..TINY };
    let info = common::write_shard(dir.path(), 4, 3, layout);
    assert_eq!((info.sequence, info.nsamples), (4, 3));
    let path = shard_path(dir.path(), 4);
    assert_eq!(info.size, std::fs::metadata(&path).unwrap().len());
    assert_eq!(info.md5, md5_of(&path));

    let mut reader = ShardReader::open(&path).unwrap();
    for frame in 0..3 {
        let read = reader.next().unwrap().unwrap();
        let written = common::sample(key(4, frame), layout);
        assert_eq!(read, written);
        assert_eq!(read.verts().unwrap(), common::points(key(4, frame), DEFAULT_VERTS_PER_HAND));
        assert_eq!(read.joints().unwrap(), common::points(key(4, frame), JOINTS_PER_HAND));
        assert_eq!(read.labels::<serde_json::Value>().unwrap(), common::labels(key(4, frame)));
        assert_eq!(read.depth(1).unwrap(), written.depth(1).unwrap());
        assert_eq!(read.mask(0).unwrap(), written.mask(0).unwrap());
        assert_eq!(read.rgb(0).unwrap().dimensions(), (layout.width, layout.height));
        assert_eq!(read.rgb_format(0).unwrap(), RgbFormat::Jpeg);
    }
    assert!(reader.next().is_none());
    assert_eq!(reader.finish().unwrap(), info);
}

#[test]
fn shards_are_plain_ustar_with_fixed_metadata_in_member_order() {
    let dir = tempfile::tempdir().unwrap();
    common::write_shard(dir.path(), 0, 2, TINY);
    // Read with the `tar` crate's own reader, independently of ours.
    let file = std::fs::File::open(shard_path(dir.path(), 0)).unwrap();
    let mut archive = tar::Archive::new(file);
    let mut names = Vec::new();
    for entry in archive.entries().unwrap() {
        let entry = entry.unwrap();
        let header = entry.header();
        assert!(header.as_ustar().is_some());
        assert_eq!(header.entry_type(), tar::EntryType::Regular);
        assert_eq!((header.mode().unwrap(), header.uid().unwrap(), header.gid().unwrap(), header.mtime().unwrap()), (0o644, 0, 0, 0));
        names.push(entry.path().unwrap().to_string_lossy().into_owned());
    }
    let expected: Vec<String> = (0..2).flat_map(|f| TINY.members().into_iter().map(move |m| format!("{}.{m}", key(0, f)))).collect();
    assert_eq!(names, expected);
    assert_eq!(names[0], "s000000f0000.cam0.depth.exr");
}

#[test]
fn same_samples_give_identical_bytes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let info_a = common::write_shard(a.path(), 9, 4, TINY);
    let info_b = common::write_shard(b.path(), 9, 4, TINY);
    assert_eq!(info_a, info_b);
    assert_eq!(std::fs::read(shard_path(a.path(), 9)).unwrap(), std::fs::read(shard_path(b.path(), 9)).unwrap());
    // A different sample changes the digest: the comparison above can fail.
    let mut writer = ShardWriter::create(b.path(), 9, &TINY.members()).unwrap();
    for frame in 0..4 {
        writer.write_sample(&common::sample_with_noise(key(9, frame), TINY, 3)).unwrap();
    }
    assert_ne!(writer.finish().unwrap().md5, info_a.md5);
}

#[test]
fn writer_refuses_samples_out_of_order_or_incomplete() {
    let dir = tempfile::tempdir().unwrap();
    let mut writer = ShardWriter::create(dir.path(), 2, &TINY.members()).unwrap();
    let err = writer.write_sample(&common::sample(key(2, 1), TINY)).unwrap_err();
    assert!(matches!(err.kind, ErrorKind::UnexpectedKey { .. }), "{err}");
    let err = writer.write_sample(&common::sample(key(3, 0), TINY)).unwrap_err();
    assert!(matches!(err.kind, ErrorKind::UnexpectedKey { .. }), "{err}");
    let mut incomplete = common::sample(key(2, 0), Layout { cameras: 1, ..TINY });
    let err = writer.write_sample(&incomplete).unwrap_err();
    assert!(matches!(err.kind, ErrorKind::MissingMember), "{err}");
    assert_eq!(err.location.member, Some(Member::Depth { camera: 1 }));
    incomplete = common::sample(key(2, 0), Layout { cameras: 3, ..TINY });
    let err = writer.write_sample(&incomplete).unwrap_err();
    assert!(matches!(err.kind, ErrorKind::UnexpectedMember { .. }), "{err}");
    writer.write_sample(&common::sample(key(2, 0), TINY)).unwrap();
    assert_eq!(writer.nsamples(), 1);
}

#[test]
fn dropped_writer_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut writer = ShardWriter::create(dir.path(), 0, &TINY.members()).unwrap();
    writer.write_sample(&common::sample(key(0, 0), TINY)).unwrap();
    assert_eq!(shard_dir_names(dir.path()).len(), 1, "the temporary file exists while writing");
    drop(writer);
    assert!(shard_dir_names(dir.path()).is_empty());
}

const KILL_CHILD_ENV: &str = "DATASET_SPEC_TEST_KILLED_WRITER_ROOT";

/// The child half of the kill test: writes two samples of a shard, says so, and waits to
/// be killed (SIGKILL: no destructor, no cleanup runs).
fn killed_writer_child(root: &Path) -> ! {
    let mut writer = ShardWriter::create(root, 0, &TINY.members()).unwrap();
    for frame in 0..2 {
        writer.write_sample(&common::sample(key(0, frame), TINY)).unwrap();
    }
    println!("\nkilled-writer-child: written");
    std::io::stdout().flush().unwrap();
    loop {
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
}

#[test]
fn killed_write_leaves_only_a_temporary_that_the_index_ignores() {
    if let Some(root) = std::env::var_os(KILL_CHILD_ENV) {
        killed_writer_child(Path::new(&root));
    }
    let dir = tempfile::tempdir().unwrap();
    let counts = Counts::new(5, 3).unwrap();
    common::write_shard(dir.path(), 1, 2, TINY);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "killed_write_leaves_only_a_temporary_that_the_index_ignores", "--nocapture", "--test-threads=1"])
        .env(KILL_CHILD_ENV, dir.path())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert!(lines.any(|l| l.unwrap() == "killed-writer-child: written"), "the child did not write");
    child.kill().unwrap();
    child.wait().unwrap();

    let names = shard_dir_names(dir.path());
    assert_eq!(names.len(), 2, "{names:?}");
    assert_eq!(names[1], "seq-000001.tar");
    assert!(names[0].starts_with(".seq-000000.tar.") && names[0].ends_with(".partial"), "{names:?}");

    let report = build_index(dir.path(), &counts).unwrap();
    assert_eq!(report.missing, [0]);
    assert_eq!(report.temporaries, [dir.path().join("shards").join(&names[0])]);
    assert!(report.invalid.is_empty() && report.unexpected.is_empty());
    assert_eq!(report.index.shardlist.len(), 1);
    assert_eq!(report.index.shardlist[0].url, "shards/seq-000001.tar");
    assert!(!report.is_complete());

    // The owner of sequence 0 clears the leftover before redoing it; others stay.
    assert!(remove_temporaries(dir.path(), 1).unwrap().is_empty());
    assert_eq!(remove_temporaries(dir.path(), 0).unwrap(), report.temporaries);
    assert_eq!(shard_dir_names(dir.path()), ["seq-000001.tar"]);
}

/// A complete tiny dataset for the damage tests: 2 sequences of 3 and 2 frames.
fn dataset() -> (tempfile::TempDir, DatasetManifest, ShardIndex, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, index) = common::write_dataset(dir.path(), Counts::new(5, 3).unwrap(), TINY);
    let shard = shard_path(dir.path(), 0);
    (dir, manifest, index, shard)
}

fn errors_of(root: &Path, index: &ShardIndex, manifest: &DatasetManifest) -> Vec<dataset_spec::Error> {
    let check = verify_shard(root, &index.shardlist[0], manifest);
    assert_eq!(check.sequence, 0);
    check.errors
}

#[test]
fn a_valid_dataset_verifies_clean() {
    let (dir, manifest, index, _) = dataset();
    for entry in &index.shardlist {
        let check = verify_shard(dir.path(), entry, &manifest);
        assert!(check.is_ok(), "{:?}", check.errors);
    }
    assert_eq!(DatasetManifest::read(dir.path()).unwrap(), manifest);
    assert_eq!(ShardIndex::read(&dir.path().join(INDEX_FILE)).unwrap(), index);
    assert_eq!(Templates::read(dir.path(), &manifest.templates).unwrap(), common::templates());
    let report = build_index(dir.path(), &manifest.counts).unwrap();
    assert!(report.is_complete());
    assert_eq!(report.index, index);
    assert_eq!(index.total_samples(), 5);
}

#[test]
fn verify_catches_a_flipped_data_byte() {
    let (dir, manifest, index, shard) = dataset();
    let mut bytes = std::fs::read(&shard).unwrap();
    bytes[512 + 100] ^= 0x01; // inside the first member's data
    std::fs::write(&shard, bytes).unwrap();
    let errors = errors_of(dir.path(), &index, &manifest);
    let checksum = errors.iter().find(|e| matches!(e.kind, ErrorKind::Checksum { .. })).expect("md5 mismatch");
    assert!(checksum.to_string().contains("seq-000000.tar"), "{checksum}");
}

#[test]
fn verify_catches_a_flipped_header_byte() {
    let (dir, manifest, index, shard) = dataset();
    let mut bytes = std::fs::read(&shard).unwrap();
    bytes[3] ^= 0x01; // the first entry's name
    std::fs::write(&shard, bytes).unwrap();
    let errors = errors_of(dir.path(), &index, &manifest);
    assert!(errors.iter().any(|e| matches!(e.kind, ErrorKind::CorruptTar { offset: 0, .. })), "{errors:?}");
}

#[test]
fn verify_catches_truncation_anywhere() {
    let (dir, manifest, index, shard) = dataset();
    let full = std::fs::read(&shard).unwrap();
    // In the end blocks, at a block boundary before them, and in the middle of the data.
    for len in [full.len() - 512, full.len() - 1024, full.len() - 1024 - 512, full.len() / 2, 100] {
        std::fs::write(&shard, &full[..len]).unwrap();
        let errors = errors_of(dir.path(), &index, &manifest);
        assert!(errors.iter().any(|e| matches!(e.kind, ErrorKind::FileSize { .. })), "{len}: {errors:?}");
        let truncated = errors.iter().find(|e| matches!(e.kind, ErrorKind::Truncated { .. }));
        assert!(truncated.is_some(), "cut at {len} of {}: {errors:?}", full.len());
        assert!(truncated.unwrap().to_string().contains("seq-000000.tar"));
    }
}

#[test]
fn verify_catches_data_after_the_end() {
    let (dir, manifest, index, shard) = dataset();
    let mut bytes = std::fs::read(&shard).unwrap();
    bytes.extend_from_slice(&[0, 0, 7]);
    std::fs::write(&shard, bytes).unwrap();
    let errors = errors_of(dir.path(), &index, &manifest);
    assert!(errors.iter().any(|e| matches!(e.kind, ErrorKind::TrailingData { .. })), "{errors:?}");
}

/// Rewrites shard 0 of the dataset with `edit` applied to each sample (index entry
/// updated, so only the content is wrong) and returns the verify errors.
fn rewrite_and_verify(edit: impl Fn(&mut Sample), members: &[Member]) -> Vec<dataset_spec::Error> {
    let (dir, manifest, mut index, _) = dataset();
    let mut writer = ShardWriter::create(dir.path(), 0, members).unwrap();
    for frame in 0..3 {
        let full = common::sample(key(0, frame), TINY);
        let mut sample = Sample::new(full.key());
        for (member, bytes) in full.members().filter(|(m, _)| members.contains(m)) {
            sample.insert(member, bytes.to_vec());
        }
        edit(&mut sample);
        writer.write_sample(&sample).unwrap();
    }
    index.shardlist[0] = writer.finish().unwrap().index_entry();
    errors_of(dir.path(), &index, &manifest)
}

fn npy_f32(shape: &[u64], data: &[f32]) -> Vec<u8> {
    use npyz::WriterBuilder;
    let mut out = Vec::new();
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut out).begin_nd().unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
    out
}

#[test]
fn verify_catches_a_missing_member() {
    let members: Vec<Member> = TINY.members().into_iter().filter(|m| *m != Member::Mask { camera: 1 }).collect();
    let errors = rewrite_and_verify(|_| {}, &members);
    assert_eq!(errors.len(), 3, "{errors:?}");
    for (frame, e) in errors.iter().enumerate() {
        assert!(matches!(e.kind, ErrorKind::MissingMember));
        assert_eq!(e.location.key, Some(key(0, frame as u32)));
        assert_eq!(
            e.to_string(),
            format!("{}, sample s000000f000{frame}, member cam1.mask.png: member is missing", e.location.file.as_ref().unwrap().display())
        );
    }
}

#[test]
fn verify_catches_a_wrong_array_shape() {
    let errors = rewrite_and_verify(
        |s| {
            s.insert(Member::Joints, npy_f32(&[2, 20, 3], &[0.5; 120]));
        },
        &TINY.members(),
    );
    assert_eq!(errors.len(), 3, "{errors:?}");
    assert!(errors.iter().all(|e| matches!(e.kind, ErrorKind::ArrayShape { .. }) && e.location.member == Some(Member::Joints)));
    assert!(errors[1].to_string().contains("s000000f0001, member joints.npy: array shape is [2, 20, 3], expected [2, 21, 3]"));
}

#[test]
fn verify_catches_nan_in_an_array() {
    let errors = rewrite_and_verify(
        |s| {
            if s.key().frame() == 2 {
                let mut verts: Vec<f32> = common::points(s.key(), DEFAULT_VERTS_PER_HAND).iter().flatten().flatten().copied().collect();
                verts[5000] = f32::NAN;
                s.insert(Member::Verts, npy_f32(&[2, DEFAULT_VERTS_PER_HAND as u64, 3], &verts));
            }
        },
        &TINY.members(),
    );
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(matches!(errors[0].kind, ErrorKind::NonFinite { index: 5000, .. }));
    assert_eq!(errors[0].location.key, Some(key(0, 2)));
}

#[test]
fn check_sample_catches_bad_images_and_sizes() {
    let mut sample = common::sample(key(0, 0), TINY);
    sample.insert(Member::Rgb { camera: 0, format: RgbFormat::Png }, b"not a png".to_vec());
    let other = common::sample(key(0, 0), Layout { width: 8, ..TINY });
    sample.insert(Member::Mask { camera: 1 }, other.get(Member::Mask { camera: 1 }).unwrap().to_vec());
    sample.insert(Member::Labels, b"[1, 2]".to_vec());
    let errors = check_sample(&sample, &TINY.members(), DEFAULT_VERTS_PER_HAND);
    let kinds: Vec<(Member, &ErrorKind)> = errors.iter().map(|e| (e.location.member.unwrap(), &e.kind)).collect();
    assert!(matches!(kinds[0], (Member::Rgb { camera: 0, .. }, ErrorKind::Image(_))), "{kinds:?}");
    assert!(matches!(kinds[1], (Member::Mask { camera: 1 }, ErrorKind::ImageSize { width: 16, found_width: 8, .. })), "{kinds:?}");
    assert!(matches!(kinds[2], (Member::Labels, ErrorKind::LabelsNotObject { .. })), "{kinds:?}");
    assert_eq!(errors.len(), 3);
}

#[test]
fn reader_reports_out_of_order_and_repeated_members() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("shards")).unwrap();
    let path = shard_path(dir.path(), 0);
    let write_tar = |names: &[&str]| {
        let mut builder = tar::Builder::new(std::fs::File::create(&path).unwrap());
        for name in names {
            let mut header = tar::Header::new_ustar();
            header.set_size(2);
            builder.append_data(&mut header, name, &b"{}"[..]).unwrap();
        }
        builder.finish().unwrap();
    };
    write_tar(&["s000000f0000.json", "s000000f0002.json"]);
    let results: Vec<_> = ShardReader::open(&path).unwrap().collect();
    assert_eq!(results.len(), 2);
    let err = results[1].as_ref().unwrap_err();
    assert!(matches!(err.kind, ErrorKind::UnexpectedKey { .. }), "{err}");
    assert!(err.to_string().contains("seq-000000.tar, sample s000000f0002"), "{err}");

    write_tar(&["s000000f0000.json", "s000000f0000.json"]);
    let err = ShardReader::open(&path).unwrap().next().unwrap().unwrap_err();
    assert!(matches!(err.kind, ErrorKind::DuplicateMember), "{err}");

    write_tar(&["s000000f0000.cam0.tiff"]);
    let err = ShardReader::open(&path).unwrap().next().unwrap().unwrap_err();
    assert!(matches!(err.kind, ErrorKind::BadMemberName { .. }), "{err}");
    assert!(ShardReader::open(&path).unwrap().finish().is_err());
}

#[test]
fn index_reports_stray_and_wrong_count_shards() {
    let dir = tempfile::tempdir().unwrap();
    let counts = Counts::new(5, 3).unwrap();
    common::write_shard(dir.path(), 0, 3, TINY);
    common::write_shard(dir.path(), 1, 1, TINY); // sequence 1 should have 2 frames
    common::write_shard(dir.path(), 2, 1, TINY); // beyond the dataset
    std::fs::write(dir.path().join("shards/notes.txt"), "x").unwrap();
    let report = build_index(dir.path(), &counts).unwrap();
    assert_eq!(report.missing, [1]);
    assert_eq!(report.invalid.len(), 1);
    assert!(matches!(report.invalid[0].kind, ErrorKind::SampleCount { expected: 2, found: 1, .. }));
    let unexpected: Vec<_> = report.unexpected.iter().map(|p| p.file_name().unwrap().to_owned()).collect();
    assert_eq!(unexpected, ["notes.txt", "seq-000002.tar"]);
    assert_eq!(report.index.shardlist.len(), 1);
}

#[test]
fn index_and_splits_use_the_wids_layout() {
    let (dir, manifest, index, _) = dataset();
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join(INDEX_FILE)).unwrap()).unwrap();
    assert_eq!(json["__kind__"], "wids-shard-index-v1");
    assert_eq!(json["wids_version"], 1);
    let first = &json["shardlist"][0];
    assert_eq!(first["url"], "shards/seq-000000.tar");
    assert_eq!(first["nsamples"], 3);
    assert_eq!(first["filesize"], std::fs::metadata(shard_path(dir.path(), 0)).unwrap().len());
    assert_eq!(first["md5sum"], md5_of(&shard_path(dir.path(), 0)));

    let split = write_split(dir.path(), "test", &index.shardlist[1..]).unwrap();
    assert_eq!(split, dir.path().join("splits/test.json"));
    let read = ShardIndex::read(&split).unwrap();
    assert_eq!(read.name.as_deref(), Some("test"));
    assert_eq!(read.shardlist[0].url, "../shards/seq-000001.tar");
    // The url resolves from the split's directory to the real shard, which verifies.
    let check = verify_shard(split.parent().unwrap(), &read.shardlist[0], &manifest);
    assert_eq!(check.sequence, 1);
    assert!(check.is_ok(), "{:?}", check.errors);
    assert!(write_split(dir.path(), "../x", &index.shardlist).is_err());
    assert_eq!(read.missing_sequences(&manifest.counts).unwrap(), [0]);
}

#[test]
fn manifest_and_templates_are_checked_on_read() {
    let (dir, manifest, _, _) = dataset();
    let faces = dir.path().join(&manifest.templates.faces);
    let mut bytes = std::fs::read(&faces).unwrap();
    *bytes.last_mut().unwrap() ^= 1;
    std::fs::write(&faces, bytes).unwrap();
    let err = Templates::read(dir.path(), &manifest.templates).unwrap_err();
    assert!(matches!(err.kind, ErrorKind::Checksum { .. }) && err.location.file == Some(faces), "{err}");

    let mut wrong = manifest.clone();
    wrong.spec_version = 99;
    assert!(matches!(wrong.write(dir.path()).unwrap_err().kind, ErrorKind::SpecVersion { .. }));
    wrong = manifest.clone();
    wrong.counts.sequences = 3;
    assert!(matches!(wrong.write(dir.path()).unwrap_err().kind, ErrorKind::BadManifest { .. }));
    let text = std::fs::read_to_string(dir.path().join("dataset.json")).unwrap();
    let (current, next) = (SPEC_VERSION, SPEC_VERSION + 1);
    std::fs::write(dir.path().join("dataset.json"), text.replace(&format!("\"spec_version\": {current}"), &format!("\"spec_version\": {next}")))
        .unwrap();
    let err = DatasetManifest::read(dir.path()).unwrap_err();
    assert!(err.to_string().contains(&format!("dataset.json: dataset spec version is {next}")), "{err}");
}

#[test]
fn a_version_3_manifest_reads_with_4023_vertices_and_samples_are_held_to_the_templates_count() {
    let (dir, manifest, index, _) = dataset();
    assert_eq!(manifest.templates.vertices_per_hand, DEFAULT_VERTS_PER_HAND);
    // Version 3 had no vertex count: every mesh had 4023 vertices.
    let path = dir.path().join("dataset.json");
    let mut json: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    json["spec_version"] = 3.into();
    json["templates"].as_object_mut().unwrap().remove("vertices_per_hand");
    std::fs::write(&path, serde_json::to_vec(&json).unwrap()).unwrap();
    let old = DatasetManifest::read(dir.path()).unwrap();
    assert_eq!((old.spec_version, old.templates.vertices_per_hand), (3, DEFAULT_VERTS_PER_HAND));
    assert!(verify_shard(dir.path(), &index.shardlist[0], &old).is_ok());
    // Written, only the current version is accepted.
    assert!(matches!(old.write(dir.path()).unwrap_err().kind, ErrorKind::SpecVersion { oldest: SPEC_VERSION, .. }));

    // Templates of another vertex count: their samples verify against them, not against 4023.
    let mut templates = common::templates();
    let small = 100;
    for hand in 0..2 {
        templates.verts[hand].truncate(small);
        templates.faces[hand].retain(|t| t.iter().all(|&i| (i as usize) < small));
    }
    let files = templates.write(dir.path()).unwrap();
    assert_eq!(files.vertices_per_hand, small);
    assert_eq!(Templates::read(dir.path(), &files).unwrap(), templates);
    let mut sample = common::sample(key(0, 0), TINY);
    assert!(check_sample(&sample, &TINY.members(), DEFAULT_VERTS_PER_HAND).is_empty());
    let errors = check_sample(&sample, &TINY.members(), small);
    assert!(errors.len() == 1 && errors[0].to_string().contains("expected [2, 100, 3]"), "{errors:?}");
    sample.set_verts(&common::points(key(0, 0), small)).unwrap();
    assert!(check_sample(&sample, &TINY.members(), small).is_empty());
    assert_eq!(sample.verts().unwrap()[1].len(), small);
}
