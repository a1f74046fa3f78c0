//! `synthgen verify`: every check a dataset can be put through without re-rendering it.
//!
//! Format checks come from `dataset_spec::verify` (size and MD5 against the index, tar
//! framing, every sample complete, images decodable, arrays of the right shape and finite).
//! On top, [`LabelCheck`] tests that the labels are plausible against the dataset's own
//! templates: a posed hand must have about the template's size and no exploded edge, each
//! keypoint must lie near its own hand's mesh, the JSON must be a whole [`FrameLabels`]
//! record, and its `sequence`/`frame` must equal the key's. These are sanity bounds, wide
//! enough for any pose and shape, that catch unit mix-ups (decimetres, millimetres), swapped
//! hands, garbage vertices, labels a reader cannot parse and mislabelled frames.

use std::collections::BTreeSet;
use std::path::Path;

use dataset_spec::verify::verify_shard;
use dataset_spec::{
    list_shards, shard_file_name, DatasetManifest, FrameLabels, HandPoints, Sample, SampleKey, ShardIndex, ShardReader, Templates, HANDS, INDEX_FILE,
};
use handmesh::metrics::EdgeLengths;
use handmesh::TriMesh;

use super::{map_parallel, DatasetError};

/// Posed-to-template ratio of a hand's bounding-box diagonal allowed by [`LabelCheck`].
pub const SIZE_RATIO: (f32, f32) = (0.5, 2.0);
/// Largest allowed ratio of a posed edge's length to the template's.
///
/// Linear blend skinning stretches the thumb web a lot: its edges run from skin
/// weighted to the index metacarpal to skin weighted to the thumb, and a wide
/// thumb abduction pulls them apart. Over every embedded key pose at every
/// corner of the shape space the largest ratio is 5.6 (right hand, edge
/// 339–1847, pose `sample_70`), and 72 of the 100 key poses exceed 2 even at the
/// template's shape; a misplaced vertex makes ratios in the tens. The test
/// below keeps this bound above what the generator can produce.
pub const MAX_EDGE_STRETCH: f64 = 8.0;
/// Largest allowed distance from a keypoint to its hand's nearest vertex, as a fraction of
/// that hand's template bounding-box diagonal.
pub const MAX_JOINT_DISTANCE: f32 = 0.25;
/// At most this many problems are kept per shard (a broken shard fails in every sample).
pub const PROBLEMS_PER_SHARD: usize = 20;

/// One problem found by [`verify_dataset`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// The shard's sequence, when the problem is in (or about) one shard.
    pub sequence: Option<u32>,
    /// The sample, when the problem is in one.
    pub key: Option<SampleKey>,
    /// What is wrong, with its location.
    pub message: String,
}

impl Problem {
    fn format(sequence: u32, error: &dataset_spec::Error) -> Self {
        Problem { sequence: Some(sequence), key: error.location.key, message: error_chain(error) }
    }
}

fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(cause) = source {
        text.push_str(": ");
        text.push_str(&cause.to_string());
        source = cause.source();
    }
    text
}

/// The outcome of [`verify_dataset`].
#[derive(Debug, Default)]
pub struct VerifyReport {
    /// Shards read.
    pub shards_checked: usize,
    /// Samples read and checked.
    pub samples_checked: u64,
    /// Bytes of the shards checked.
    pub bytes: u64,
    /// Every problem, dataset-level ones first, then by shard.
    pub problems: Vec<Problem>,
    /// Problems not kept because a shard had more than [`PROBLEMS_PER_SHARD`].
    pub problems_omitted: usize,
}

impl VerifyReport {
    /// Whether the dataset passed.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// The sequences with at least one problem, ascending.
    pub fn bad_sequences(&self) -> Vec<u32> {
        self.problems.iter().filter_map(|p| p.sequence).collect::<BTreeSet<_>>().into_iter().collect()
    }

    /// The shard file names of [`bad_sequences`](Self::bad_sequences).
    pub fn bad_shards(&self) -> Vec<String> {
        self.bad_sequences().into_iter().map(shard_file_name).collect()
    }
}

/// Label sanity bounds derived from the templates (see the module docs).
pub struct LabelCheck {
    hands: [HandBounds; HANDS],
}

struct HandBounds {
    diagonal: f32,
    /// The template's edges.
    edges: EdgeLengths,
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn bbox_diagonal(points: &[[f32; 3]]) -> f32 {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    distance(lo, hi)
}

impl LabelCheck {
    /// The bounds of `templates`.
    pub fn new(templates: &Templates) -> Self {
        let hand = |h: usize| {
            let template = TriMesh::new(templates.verts[h].clone(), templates.faces[h].clone());
            HandBounds { diagonal: bbox_diagonal(&template.positions), edges: EdgeLengths::new(&template) }
        };
        LabelCheck { hands: [hand(0), hand(1)] }
    }

    /// Problems of `sample`'s labels, as messages (empty when plausible); `Err` when a
    /// member does not decode (labels that are no [`FrameLabels`] among them).
    pub fn check(&self, sample: &Sample) -> Result<Vec<String>, dataset_spec::Error> {
        let verts = sample.verts()?;
        let joints = sample.joints()?;
        let labels: FrameLabels = sample.labels()?;
        let mut problems = self.check_points(&verts, &joints);
        let key = sample.key();
        for (field, value, expected) in [("sequence", labels.sequence, key.sequence()), ("frame", labels.frame, key.frame())] {
            if value != expected {
                problems.push(format!("json: {field} is {value}, the key says {expected}"));
            }
        }
        Ok(problems)
    }

    fn check_points(&self, verts: &HandPoints, joints: &HandPoints) -> Vec<String> {
        let mut problems = Vec::new();
        let names = ["left", "right"];
        for (h, bounds) in self.hands.iter().enumerate() {
            let posed = &verts[h];
            let ratio = bbox_diagonal(posed) / bounds.diagonal;
            if !(SIZE_RATIO.0..=SIZE_RATIO.1).contains(&ratio) {
                problems.push(format!(
                    "verts.npy: the {} hand is {ratio:.3} times the template's size (bounding-box diagonal), expected {}..{}",
                    names[h], SIZE_RATIO.0, SIZE_RATIO.1
                ));
            }
            let (ratio, (a, b)) = bounds.edges.ratios(posed).fold((0.0, (0, 0)), |worst, e| if e.0 > worst.0 { e } else { worst });
            if ratio > MAX_EDGE_STRETCH {
                problems.push(format!(
                    "verts.npy: {} hand edge {a}-{b} is {ratio:.2} times its template length, expected at most {MAX_EDGE_STRETCH}",
                    names[h]
                ));
            }
            let limit = MAX_JOINT_DISTANCE * bounds.diagonal;
            for (j, &joint) in joints[h].iter().enumerate() {
                let nearest = posed.iter().map(|&v| distance(v, joint)).fold(f32::INFINITY, f32::min);
                if nearest > limit {
                    problems.push(format!(
                        "joints.npy: {} hand keypoint {j} is {nearest:.4} m from its nearest vertex, expected at most {limit:.4} m",
                        names[h]
                    ));
                }
            }
        }
        problems
    }
}

/// Verifies the dataset at `root` on `threads` threads, calling `on_shard(bytes)` as each
/// shard is done. Errors only when the dataset cannot be verified at all (no readable
/// `dataset.json` or `shardindex.json`); everything else is a [`Problem`] in the report.
pub fn verify_dataset(root: &Path, threads: usize, on_shard: &(dyn Fn(u64) + Sync)) -> Result<VerifyReport, DatasetError> {
    let manifest = DatasetManifest::read(root)?;
    let index_path = root.join(INDEX_FILE);
    if !index_path.exists() {
        return Err(DatasetError::NoIndex { root: root.to_owned() });
    }
    let index = ShardIndex::read(&index_path)?;
    let mut report = VerifyReport::default();
    let labels = match Templates::read(root, &manifest.templates) {
        Ok(templates) => Some(LabelCheck::new(&templates)),
        Err(e) => {
            report.problems.push(Problem { sequence: None, key: None, message: format!("{}; labels not checked", error_chain(&e)) });
            None
        }
    };
    for sequence in index.missing_sequences(&manifest.counts)? {
        let message = format!("sequence {sequence} ({}) is not in {INDEX_FILE}", shard_file_name(sequence));
        report.problems.push(Problem { sequence: Some(sequence), key: None, message });
    }
    let indexed: BTreeSet<u32> = index.shardlist.iter().map(|e| e.sequence()).collect::<Result<_, _>>()?;
    let listing = list_shards(root, &manifest.counts)?;
    for &(sequence, _) in listing.shards.iter().filter(|(s, _)| !indexed.contains(s)) {
        let message = format!("{} is present but not in {INDEX_FILE}; run `synthgen index`", shard_file_name(sequence));
        report.problems.push(Problem { sequence: Some(sequence), key: None, message });
    }
    for path in &listing.unexpected {
        report.problems.push(Problem { sequence: None, key: None, message: format!("{}: not a file of the dataset", path.display()) });
    }
    let check = |entry: &dataset_spec::ShardEntry| {
        let shard = verify_shard(root, entry, &manifest);
        let mut problems: Vec<Problem> = shard.errors.iter().map(|e| Problem::format(shard.sequence, e)).collect();
        // Labels only of shards that passed the format checks: a damaged shard would
        // repeat its one fault in every sample.
        if let (Some(labels), true) = (&labels, shard.is_ok()) {
            problems.extend(label_problems(&entry.path(root), shard.sequence, labels));
        }
        on_shard(entry.filesize);
        (shard.samples_checked, entry.filesize, problems)
    };
    for (samples, bytes, mut problems) in map_parallel(&index.shardlist, threads, check) {
        report.shards_checked += 1;
        report.samples_checked += samples;
        report.bytes += bytes;
        report.problems_omitted += problems.len().saturating_sub(PROBLEMS_PER_SHARD);
        problems.truncate(PROBLEMS_PER_SHARD);
        report.problems.extend(problems);
    }
    Ok(report)
}

fn label_problems(path: &Path, sequence: u32, labels: &LabelCheck) -> Vec<Problem> {
    let reader = match ShardReader::open(path) {
        Ok(reader) => reader,
        Err(e) => return vec![Problem::format(sequence, &e)],
    };
    let mut problems = Vec::new();
    for sample in reader {
        let sample = match sample {
            Ok(sample) => sample,
            Err(e) => {
                // Changed since the format pass read it (a concurrent writer): report it.
                problems.push(Problem::format(sequence, &e));
                break;
            }
        };
        match labels.check(&sample) {
            Ok(found) => problems.extend(found.into_iter().map(|message| Problem {
                sequence: Some(sequence),
                key: Some(sample.key()),
                message: format!("{}, sample {}: {message}", path.display(), sample.key()),
            })),
            Err(e) => problems.push(Problem::format(sequence, &e.in_file(path))),
        }
    }
    problems
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assets::{HandAsset, HandSide};
    use crate::motion::ShapeParams;
    use crate::poses::default_key_poses;

    /// The bounds are wide enough for every pose and shape the generator makes:
    /// each key pose at each of the 32 corners of the shape space (every shape
    /// parameter at −1 or +1) passes, for both hands.
    #[test]
    fn every_key_pose_at_every_shape_corner_passes_the_label_check() {
        let assets = [HandSide::Left, HandSide::Right].map(|side| HandAsset::default_hand(side).unwrap());
        let templates = Templates {
            verts: std::array::from_fn(|h| assets[h].mesh.positions.clone()),
            faces: std::array::from_fn(|h| assets[h].mesh.triangles.clone()),
        };
        let check = LabelCheck::new(&templates);
        let key_poses = default_key_poses();
        // Every shape parameter at −1 or +1, through the mapping the generator itself uses.
        let shape_corner = |corner: u32| ShapeParams(std::array::from_fn(|k| if corner >> k & 1 == 1 { 1.0 } else { -1.0 }));
        let mut worst = 0f64;
        for key_pose in &key_poses.poses {
            let right = key_pose.pose(&assets[1]);
            let poses = [right.mirrored(), right];
            for corner in 0..32 {
                let shape = shape_corner(corner);
                let posed = std::array::from_fn::<_, 2, _>(|h| assets[h].pose(&poses[h], &shape.to_shape(&assets[h])));
                let verts = std::array::from_fn(|h| posed[h].vertices.clone());
                let joints = std::array::from_fn(|h| posed[h].keypoints.to_vec());
                let problems = check.check_points(&verts, &joints);
                assert!(problems.is_empty(), "key pose {}, shape corner {corner:05b}: {problems:?}", key_pose.name);
                for (h, hand) in check.hands.iter().enumerate() {
                    worst = hand.edges.ratios(&verts[h]).map(|(ratio, _)| ratio).fold(worst, f64::max);
                }
            }
        }
        // Not so wide that it checks nothing: the worst stretch is within a factor 2 of the bound.
        assert!(worst > MAX_EDGE_STRETCH / 2.0, "largest stretch {worst}");
    }
}
