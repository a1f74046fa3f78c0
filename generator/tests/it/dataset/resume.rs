//! Opening an output directory and resuming in it.

use dataset_spec::{shard_path, DatasetManifest, RendererInfo, SHARDS_DIR};
use synthgen::dataset::{open_output, plan_work, DatasetDescription, DatasetError, DatasetPlan, OutputState, ResumeCheck, TaskAssignment};

use super::util::{description, members, snapshot, write_dataset, write_shard};

#[test]
fn resume_redoes_only_the_deleted_and_the_partial_shard() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let plan = write_dataset(root, 10, 2); // 5 sequences
    let kept = std::fs::read(shard_path(root, 4)).unwrap();
    std::fs::remove_file(shard_path(root, 1)).unwrap();
    // A killed writer of sequence 3 leaves its temporary file and no shard.
    std::fs::rename(shard_path(root, 3), root.join(SHARDS_DIR).join(".seq-000003.tar.Ab12Cd.partial")).unwrap();

    // The same description again matches, writing nothing.
    let before = snapshot(root);
    assert_eq!(open_output(root, &description(plan, 7)).unwrap(), OutputState::Matched);
    assert_eq!(snapshot(root), before);

    for check in [ResumeCheck::Full, ResumeCheck::Size] {
        let work = plan_work(root, &plan, &TaskAssignment::single(), check).unwrap();
        assert_eq!(work.todo, [1, 3], "{check:?}");
        assert_eq!(work.done, [0, 2, 4], "{check:?}");
        assert!(work.rejected.is_empty());
    }
    assert!(!root.join(SHARDS_DIR).join(".seq-000003.tar.Ab12Cd.partial").exists(), "the temporary file was not removed");

    // Only the task owning a sequence sees it, and removes only its own leftovers.
    std::fs::write(root.join(SHARDS_DIR).join(".seq-000001.tar.Zz99Yy.partial"), b"partial").unwrap();
    let odd = plan_work(root, &plan, &TaskAssignment::new(0, 2).unwrap(), ResumeCheck::Full).unwrap();
    assert_eq!((odd.todo.as_slice(), odd.done.as_slice()), (&[][..], &[0, 2, 4][..]));
    assert!(root.join(SHARDS_DIR).join(".seq-000001.tar.Zz99Yy.partial").exists());
    let even = plan_work(root, &plan, &TaskAssignment::new(1, 2).unwrap(), ResumeCheck::Full).unwrap();
    assert_eq!((even.todo.as_slice(), even.removed_temporaries.len()), (&[1, 3][..], 1));

    // Redoing exactly those gives the original bytes back; the rest was not touched.
    for &sequence in &even.todo {
        write_shard(root, &plan, sequence, &members());
    }
    assert_eq!(std::fs::read(shard_path(root, 4)).unwrap(), kept);
    assert!(plan_work(root, &plan, &TaskAssignment::single(), ResumeCheck::Full).unwrap().todo.is_empty());
}

#[test]
fn a_damaged_shard_under_its_final_name_is_redone_after_a_full_check() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let plan = write_dataset(root, 6, 3);
    let path = shard_path(root, 1);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 2048]).unwrap();
    let work = plan_work(root, &plan, &TaskAssignment::single(), ResumeCheck::Full).unwrap();
    assert_eq!(work.todo, [1]);
    assert!(work.rejected[0].to_string().contains("seq-000001.tar"), "{}", work.rejected[0]);
    // Without an index, the size check trusts the atomic rename.
    assert!(plan_work(root, &plan, &TaskAssignment::single(), ResumeCheck::Size).unwrap().todo.is_empty());
}

#[test]
fn a_different_config_is_refused_naming_the_fields_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let plan = write_dataset(root, 6, 3);
    std::fs::write(root.join(SHARDS_DIR).join(".seq-000001.tar.Qq11Ww.partial"), b"x").unwrap();
    let before = snapshot(root);

    let mut other = description(DatasetPlan::new(8, 3).unwrap(), 8);
    other.config["scene"]["hdri_strength"] = serde_json::json!(2.0);
    other.rig["cameras"][0]["width"] = serde_json::json!(16);
    match open_output(root, &other) {
        Err(DatasetError::ConfigMismatch { fields, .. }) => assert_eq!(
            fields.iter().map(|f| f.field.as_str()).collect::<Vec<_>>(),
            ["seed", "counts.frames", "config.scene.hdri_strength", "rig.cameras[0].width"],
        ),
        other => panic!("expected a config mismatch, got {other:?}"),
    }
    let error = open_output(root, &other).unwrap_err().to_string();
    assert!(error.contains("seed (the dataset's 7, this run's 8)"), "{error}");
    let mut moved = description(plan, 7);
    moved.templates.verts[1][17][0] += 0.001;
    let error = open_output(root, &moved).unwrap_err();
    assert!(error.to_string().contains("Differing fields: templates"), "{error}");
    assert!(error.to_string().contains("nothing was changed"), "{error}");
    assert_eq!(snapshot(root), before, "a refused run changed the directory");
}

/// Cycles' pixels change between Blender releases: a dataset resumes only with its own build.
#[test]
fn a_different_blender_is_refused_naming_both_versions() {
    let dir = tempfile::tempdir().unwrap();
    let plan = DatasetPlan::new(4, 2).unwrap();
    let blender = |version: &str, hash: &str| RendererInfo {
        blender_version: version.to_owned(),
        blender_build_hash: hash.to_owned(),
        denoiser: Some("OpenImageDenoise 2.3.3".to_owned()),
    };
    let first = DatasetDescription { renderer: Some(blender("4.5.17 LTS", "2f5ec98689b8")), ..description(plan, 7) };
    assert_eq!(open_output(dir.path(), &first).unwrap(), OutputState::Created);
    assert_eq!(DatasetManifest::read(dir.path()).unwrap().renderer, first.renderer);
    assert_eq!(open_output(dir.path(), &first).unwrap(), OutputState::Matched);

    let other = DatasetDescription { renderer: Some(blender("4.5.3 LTS", "67807e1800cc")), ..description(plan, 7) };
    let error = open_output(dir.path(), &other).unwrap_err().to_string();
    assert!(error.contains(r#"renderer.blender_version (the dataset's "4.5.17 LTS", this run's "4.5.3 LTS")"#), "{error}");
    assert!(error.contains("renderer.blender_build_hash"), "{error}");
    // Labels only (no renderer) does not resume a rendered dataset either.
    let labels_only = description(plan, 7);
    assert!(open_output(dir.path(), &labels_only).unwrap_err().to_string().contains("renderer"));
}

#[test]
fn concurrent_tasks_agree_on_one_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("out");
    let plan = DatasetPlan::new(40, 4).unwrap();
    let states: Vec<OutputState> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..8).map(|_| scope.spawn(|| open_output(&root, &description(plan, 7)).unwrap())).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(states.iter().filter(|s| **s == OutputState::Created).count(), 1, "{states:?}");
    let manifest = DatasetManifest::read(&root).unwrap();
    assert_eq!(manifest.counts, plan.counts());
    // No staging leftovers.
    let names: Vec<String> = std::fs::read_dir(&root).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    let mut names = names;
    names.sort();
    assert_eq!(names, ["dataset.json", "templates"]);
}
