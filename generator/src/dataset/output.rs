//! Opening an output directory safely and resuming in it.
//!
//! [`open_output`] is the first thing a render task does: it either creates the dataset
//! (templates, then `dataset.json`, each published without overwriting anything) or checks
//! that the one already there has exactly the description this run would write, and
//! otherwise stops with [`DatasetError::ConfigMismatch`], naming every differing field,
//! before anything is written. Any number of tasks may call it at once on one shared
//! directory: each stages its files in a private temporary directory and publishes them
//! with a hard link, which fails instead of replacing when the name exists, so the first
//! task's `dataset.json` wins, whole, and every other task compares itself against it.
//!
//! [`plan_work`] then splits this task's sequences into finished shards (checked, then
//! skipped) and sequences to (re)render, after deleting the task's own leftover temporary
//! files. Only the owner of a sequence ever touches its files, so tasks never race.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dataset_spec::{
    remove_temporaries, shard_path, DatasetManifest, GeneratorInfo, Member, RendererInfo, ShardIndex, ShardReader, Templates, INDEX_FILE,
    MANIFEST_FILE, SPEC_VERSION, TEMPLATE_FACES_FILE, TEMPLATE_VERTS_FILE,
};

use super::error::FieldDifference;
use super::{DatasetError, DatasetPlan, TaskAssignment};

/// Everything `dataset.json` records, before the templates are written: what a render
/// run is asked to produce. Two runs with equal descriptions produce identical shards.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetDescription {
    /// The program and build writing the dataset.
    pub generator: GeneratorInfo,
    /// The master seed.
    pub seed: u64,
    /// The full generator configuration, serialised.
    pub config: serde_json::Value,
    /// The camera rig, serialised.
    pub rig: serde_json::Value,
    /// The Blender that renders the pixels; `None` for labels only.
    pub renderer: Option<RendererInfo>,
    /// The members every sample has.
    pub members: Vec<Member>,
    /// Frames and sequences.
    pub plan: DatasetPlan,
    /// The two template meshes.
    pub templates: Templates,
}

impl DatasetDescription {
    /// The generator info of this build of synthgen (version from Cargo, git revision
    /// from `SYNTHGEN_GIT_REVISION` at build time when the build sets it).
    pub fn this_generator() -> GeneratorInfo {
        GeneratorInfo {
            name: env!("CARGO_PKG_NAME").to_owned(),
            version: env!("CARGO_PKG_VERSION").to_owned(),
            git_revision: option_env!("SYNTHGEN_GIT_REVISION").map(str::to_owned),
        }
    }
}

/// What [`open_output`] found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum OutputState {
    /// This call created `dataset.json` (and the templates).
    Created,
    /// A `dataset.json` with the same description was already there (an earlier run or a
    /// concurrent task); resume in it.
    Matched,
}

/// Creates the dataset described by `description` in `root`, or checks that the dataset
/// already there matches it. See the module docs for the concurrency guarantee.
pub fn open_output(root: &Path, description: &DatasetDescription) -> Result<OutputState, DatasetError> {
    let manifest_path = root.join(MANIFEST_FILE);
    if manifest_path.exists() {
        check_existing(root, description)?;
        return Ok(OutputState::Matched);
    }
    std::fs::create_dir_all(root).map_err(|e| DatasetError::io(root, "cannot create the output directory", e))?;
    // Stage everything privately, on the same file system, so each file is published whole.
    let staging = tempfile::Builder::new()
        .prefix(".staging-")
        .suffix(".partial")
        .tempdir_in(root)
        .map_err(|e| DatasetError::io(root, "cannot create a staging directory", e))?;
    let files = description.templates.write(staging.path())?;
    let manifest = DatasetManifest {
        spec_version: SPEC_VERSION,
        generator: description.generator.clone(),
        seed: description.seed,
        config: description.config.clone(),
        rig: description.rig.clone(),
        renderer: description.renderer.clone(),
        members: sorted_members(&description.members),
        templates: files,
        counts: description.plan.counts(),
    };
    manifest.write(staging.path())?;
    // Templates first: dataset.json is the commit point, and it must never name files that
    // are not there yet. A template already present (a concurrent task's) is left alone; its
    // MD5 is checked against whichever manifest wins.
    for name in [TEMPLATE_VERTS_FILE, TEMPLATE_FACES_FILE] {
        let target = root.join(name);
        let dir = target.parent().expect("template paths have a directory");
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, "cannot create the templates directory", e))?;
        publish(&staging.path().join(name), &target)?;
    }
    let created = publish(&staging.path().join(MANIFEST_FILE), &manifest_path)?;
    check_existing(root, description)?;
    Ok(if created { OutputState::Created } else { OutputState::Matched })
}

/// Hard-links `staged` to `target` unless `target` exists; returns whether it linked.
/// `link(2)` is atomic and never replaces, on local file systems and on NFS/Lustre alike.
fn publish(staged: &Path, target: &Path) -> Result<bool, DatasetError> {
    match std::fs::hard_link(staged, target) {
        Ok(()) => {
            let dir = target.parent().expect("dataset files have a directory");
            std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(|e| DatasetError::io(dir, "cannot sync the directory", e))?;
            Ok(true)
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
        Err(e) => Err(DatasetError::io(target, "cannot publish the file (hard link from the staging directory)", e)),
    }
}

fn sorted_members(members: &[Member]) -> Vec<Member> {
    let mut members = members.to_vec();
    members.sort();
    members.dedup();
    members
}

/// Reads the dataset at `root` and compares it with `description`, field by field.
fn check_existing(root: &Path, description: &DatasetDescription) -> Result<(), DatasetError> {
    let existing = DatasetManifest::read(root)?;
    let mut fields = manifest_differences(&existing, description);
    if fields.is_empty() {
        // Same description, so the templates must be the same too; reading them also
        // checks their MD5s against the manifest.
        let templates = Templates::read(root, &existing.templates)?;
        if templates != description.templates {
            fields.push(FieldDifference { field: "templates".to_owned(), values: None });
        }
    }
    if fields.is_empty() {
        Ok(())
    } else {
        Err(DatasetError::ConfigMismatch { root: root.to_owned(), fields })
    }
}

/// The fields in which `existing` differs from what `description` would write, as dotted
/// paths (`seed`, `config.scene.hdri_strength`, `counts.frames`, …) with both values. The
/// templates are compared separately (by content), since their MD5s are only known once
/// written.
pub fn manifest_differences(existing: &DatasetManifest, description: &DatasetDescription) -> Vec<FieldDifference> {
    use serde_json::{json, to_value, Value};
    let counts = |frames: u64, per_sequence: u32| json!({ "frames": frames, "frames_per_sequence": per_sequence });
    let members = |members: &[Member]| Value::String(members.iter().map(Member::name).collect::<Vec<_>>().join(" "));
    let existing_parts = [
        ("spec_version", json!(existing.spec_version)),
        ("generator", to_value(&existing.generator).expect("plain data")),
        ("seed", json!(existing.seed)),
        ("members", members(&existing.members)),
        ("counts", counts(existing.counts.frames, existing.counts.frames_per_sequence)),
        ("config", existing.config.clone()),
        ("rig", existing.rig.clone()),
        ("renderer", to_value(&existing.renderer).expect("plain data")),
    ];
    let described_parts = [
        json!(SPEC_VERSION),
        to_value(&description.generator).expect("plain data"),
        json!(description.seed),
        members(&sorted_members(&description.members)),
        counts(description.plan.frames(), description.plan.frames_per_sequence()),
        description.config.clone(),
        description.rig.clone(),
        to_value(&description.renderer).expect("plain data"),
    ];
    let mut fields = Vec::new();
    for ((path, a), b) in existing_parts.iter().zip(&described_parts) {
        json_differences(path, a, b, &mut fields);
    }
    fields
}

/// Appends the dotted paths at which `a` and `b` differ (`config.camera[1].width`), with
/// both values where they are scalars.
fn json_differences(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<FieldDifference>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(a), Value::Object(b)) => {
            let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
            for key in keys {
                let null = Value::Null;
                json_differences(&format!("{path}.{key}"), a.get(key).unwrap_or(&null), b.get(key).unwrap_or(&null), out);
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                json_differences(&format!("{path}[{i}]"), x, y, out);
            }
        }
        _ if a != b => {
            let short = |v: &Value| (!v.is_array() && !v.is_object()).then(|| v.to_string()).filter(|s| s.len() <= 80);
            let values = short(a).zip(short(b));
            out.push(FieldDifference { field: path.to_owned(), values });
        }
        _ => {}
    }
}

/// How [`plan_work`] checks a shard that is present under its final name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResumeCheck {
    /// Read it whole: tar framing, keys, sample count against the plan, and MD5 and size
    /// against `shardindex.json` where the index lists it.
    Full,
    /// Only its size against `shardindex.json` where listed; otherwise trust that a file
    /// under a final name is complete (the writer renames only finished shards).
    Size,
}

/// The work of one task in an output directory, from [`plan_work`].
#[derive(Debug, Default)]
pub struct WorkPlan {
    /// The task's sequences whose shards are present and passed the check: skip them.
    pub done: Vec<u32>,
    /// The task's sequences to render, ascending: no shard, or one that failed the check.
    pub todo: Vec<u32>,
    /// The shards that were present but failed the check, with why; they are in `todo`
    /// and get replaced when re-rendered.
    pub rejected: Vec<DatasetError>,
    /// Temporary files of interrupted writes of the task's sequences, now deleted.
    pub removed_temporaries: Vec<PathBuf>,
}

/// Sorts `assignment`'s sequences of `plan` under `root` into done and to-do, checking
/// each present shard with `check`, and deletes the task's leftover temporary files.
/// Call it after [`open_output`], which guarantees `plan` is the dataset's.
pub fn plan_work(root: &Path, plan: &DatasetPlan, assignment: &TaskAssignment, check: ResumeCheck) -> Result<WorkPlan, DatasetError> {
    let recorded = recorded_shards(root)?;
    let mut work = WorkPlan::default();
    for sequence in assignment.sequences(plan) {
        work.removed_temporaries.extend(remove_temporaries(root, sequence)?);
        let path = shard_path(root, sequence);
        let metadata = match std::fs::metadata(&path) {
            Ok(metadata) => metadata,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                work.todo.push(sequence);
                continue;
            }
            Err(e) => return Err(DatasetError::io(&path, "cannot inspect the shard", e)),
        };
        let frames = plan.frames_in(sequence).expect("the assignment yields only planned sequences");
        match check_shard(&path, metadata.len(), frames, recorded.get(&sequence), check) {
            Ok(()) => work.done.push(sequence),
            Err(e) => {
                work.todo.push(sequence);
                work.rejected.push(e);
            }
        }
    }
    Ok(work)
}

/// Size and MD5 of each shard `shardindex.json` lists, by sequence (empty without one).
fn recorded_shards(root: &Path) -> Result<BTreeMap<u32, (u64, String)>, DatasetError> {
    let path = root.join(INDEX_FILE);
    if !path.exists() {
        return Ok(BTreeMap::new());
    }
    let index = ShardIndex::read(&path)?;
    index.shardlist.iter().map(|entry| -> Result<_, DatasetError> { Ok((entry.sequence()?, (entry.filesize, entry.md5sum.clone()))) }).collect()
}

fn check_shard(path: &Path, size: u64, frames: u32, recorded: Option<&(u64, String)>, check: ResumeCheck) -> Result<(), DatasetError> {
    use dataset_spec::ErrorKind;
    let fail = |kind: ErrorKind| Err(DatasetError::Format(dataset_spec::Error::from(kind).in_file(path)));
    if let Some(&(filesize, _)) = recorded {
        if filesize != size {
            return fail(ErrorKind::FileSize { expected: filesize, found: size });
        }
    }
    if check == ResumeCheck::Size {
        return Ok(());
    }
    let info = ShardReader::open(path).and_then(ShardReader::finish)?;
    if info.nsamples != u64::from(frames) {
        return fail(ErrorKind::SampleCount { expected: frames.into(), found: info.nsamples, source_of_truth: "dataset.json counts" });
    }
    if let Some((_, md5)) = recorded {
        if *md5 != info.md5 {
            return fail(ErrorKind::Checksum { expected: md5.clone(), found: info.md5 });
        }
    }
    Ok(())
}
