//! [`DatasetError`]: what can go wrong planning, resuming, indexing, verifying or splitting
//! a dataset. Format-level problems stay [`dataset_spec::Error`]s (with their file, key and
//! member) and travel as the source.

use std::path::PathBuf;

/// An error of the dataset stage. Messages name the flag, variable, file or field and say
/// what was expected.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A frame count (`--frames`) that is not a positive whole number with an optional
    /// `k`/`M`/`G` suffix.
    #[error("bad frame count {text:?}: {reason} (expected a positive whole number such as 200, 10k, 2.5k or 1M)")]
    BadFrames {
        /// The count as given.
        text: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Counts that the format cannot hold (zero frames per sequence, too many sequences).
    #[error("cannot plan the dataset")]
    Plan(#[source] dataset_spec::Error),
    /// A task index or count (flag or scheduler variable) that is not usable.
    #[error("bad task assignment: {detail}")]
    BadTask {
        /// What is wrong, naming the flag or variable and its value.
        detail: String,
    },
    /// The output directory holds a dataset with a different description.
    #[error(
        "{} holds a dataset of a different configuration; nothing was changed. Differing fields: {}. \
         Use another --out directory, or delete that one to start over",
        root.display(), fields.iter().map(FieldDifference::to_string).collect::<Vec<_>>().join(", ")
    )]
    ConfigMismatch {
        /// The output directory.
        root: PathBuf,
        /// Every field in which its `dataset.json` differs from this run's.
        fields: Vec<FieldDifference>,
    },
    /// A file or directory could not be read or written.
    #[error("{}: {what}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What could not be done, e.g. `cannot create the output directory`.
        what: &'static str,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The dataset format reported an error (it names the file, key and member).
    #[error(transparent)]
    Format(#[from] dataset_spec::Error),
    /// A dataset without `shardindex.json` where one is needed.
    #[error("{} has no shardindex.json; run `synthgen index {}` first", root.display(), root.display())]
    NoIndex {
        /// The dataset's root directory.
        root: PathBuf,
    },
    /// A sample whose labels do not fit the statistics (`synthgen stats`): cameras other than
    /// the earlier frames', a skeleton of another size.
    #[error("{}sample {key}: {detail}", file.as_ref().map(|f| format!("{}, ", f.display())).unwrap_or_default())]
    Labels {
        /// The shard holding the sample, once known (added by the caller that read it).
        file: Option<PathBuf>,
        /// The sample's key.
        key: dataset_spec::SampleKey,
        /// What does not fit.
        detail: String,
    },
    /// Statistics counted over different camera layouts do not add up.
    #[error("{}: {detail}", root.display())]
    Layout {
        /// The dataset's root directory.
        root: PathBuf,
        /// What does not add up, e.g. the two camera counts.
        detail: String,
    },
    /// The statistics figure could not be drawn.
    #[error("drawing the statistics figure")]
    Figure(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// A test-split size outside what the dataset allows.
    #[error("bad test split {text:?}: {reason}")]
    BadSplit {
        /// The size as given: a count of sequences or a fraction.
        text: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, what: &'static str, source: std::io::Error) -> Self {
        DatasetError::Io { path: path.into(), what, source }
    }
}

/// A field in which a dataset's `dataset.json` differs from what a run would write.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldDifference {
    /// Dotted path: `seed`, `config.scene.hdri_strength`, `renderer.blender_version`.
    pub field: String,
    /// The dataset's value and this run's, as compact JSON, when the two are short scalars
    /// worth printing (not for the templates, arrays or objects).
    pub values: Option<(String, String)>,
}

impl std::fmt::Display for FieldDifference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.values {
            Some((dataset, run)) => write!(f, "{} (the dataset's {dataset}, this run's {run})", self.field),
            None => f.write_str(&self.field),
        }
    }
}
