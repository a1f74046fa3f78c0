//! What a dataset is made of and who makes which part: [`parse_frames`] reads `--frames`,
//! [`DatasetPlan`] cuts the frames into sequences (one sequence = one shard = the unit of
//! work), and [`TaskAssignment`] says which sequences one task of a job array renders.
//!
//! Tasks own sequences round-robin (`sequence % count == index`): every sequence has
//! exactly one owner, the tasks' loads differ by at most one sequence, and the short last
//! sequence does not pile onto one task's tail as it would with contiguous blocks.

use std::fmt;

use dataset_spec::Counts;

use super::DatasetError;

/// Parses a frame count: a whole number with an optional decimal suffix `k` (10³),
/// `M` (10⁶) or `G` (10⁹), such as `200`, `10k`, `2.5k`, `1M`. Underscores may separate
/// digits (`1_000`). Zero, negative, fractional results and anything else are errors.
///
/// A lower-case `m` is refused rather than guessed: it reads as milli as easily as mega.
pub fn parse_frames(text: &str) -> Result<u64, DatasetError> {
    let bad = |reason: &str| DatasetError::BadFrames { text: text.to_owned(), reason: reason.to_owned() };
    let trimmed = text.trim();
    let (number, scale) = match trimmed.char_indices().last() {
        Some((i, 'k' | 'K')) => (&trimmed[..i], 3),
        Some((i, 'M')) => (&trimmed[..i], 6),
        Some((i, 'G')) => (&trimmed[..i], 9),
        Some((_, 'm')) => return Err(bad("lower-case 'm' is ambiguous; write M for a million")),
        Some(_) => (trimmed, 0),
        None => return Err(bad("empty")),
    };
    let number = number.replace('_', "");
    let (whole, fraction) = number.split_once('.').unwrap_or((number.as_str(), ""));
    let digits_only = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if whole.is_empty() || !digits_only(whole) || !digits_only(fraction) || (number.contains('.') && fraction.is_empty()) {
        return Err(bad("not a number"));
    }
    if fraction.len() > scale {
        return Err(bad("not a whole number of frames"));
    }
    // Exact decimal arithmetic: digits of whole and fraction, then the remaining zeros.
    let mantissa: String = format!("{whole}{fraction}{}", "0".repeat(scale - fraction.len()));
    let frames: u64 = mantissa.parse().map_err(|_| bad("too large"))?;
    if frames == 0 {
        return Err(bad("a dataset needs at least one frame"));
    }
    Ok(frames)
}

/// The frames of a dataset cut into sequences of `frames_per_sequence` (the last one may be
/// shorter). Frame `f` of sequence `s` is frame `s * frames_per_sequence + f` overall.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DatasetPlan {
    counts: Counts,
}

impl DatasetPlan {
    /// The plan of `frames` frames in sequences of `frames_per_sequence`; errors when
    /// either is 0 or the sequences do not fit the format's six-digit numbering.
    pub fn new(frames: u64, frames_per_sequence: u32) -> Result<Self, DatasetError> {
        Ok(DatasetPlan { counts: Counts::new(frames, frames_per_sequence).map_err(DatasetError::Plan)? })
    }

    /// The plan that `counts` (e.g. from an existing `dataset.json`) describe.
    pub fn from_counts(counts: Counts) -> Self {
        DatasetPlan { counts }
    }

    /// The counts as `dataset.json` records them.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Total frames.
    pub fn frames(&self) -> u64 {
        self.counts.frames
    }

    /// Number of sequences (and shards).
    pub fn sequences(&self) -> u32 {
        self.counts.sequences
    }

    /// Frames of every sequence but possibly the last.
    pub fn frames_per_sequence(&self) -> u32 {
        self.counts.frames_per_sequence
    }

    /// Frames of `sequence`, or `None` past the end.
    pub fn frames_in(&self, sequence: u32) -> Option<u32> {
        self.counts.frames_in_sequence(sequence)
    }

    /// The dataset-wide index of frame 0 of `sequence`.
    pub fn first_frame(&self, sequence: u32) -> u64 {
        u64::from(sequence) * u64::from(self.counts.frames_per_sequence)
    }
}

/// Where a [`TaskAssignment`] came from, for logs and error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskSource {
    /// No flag and no scheduler variable: one task does everything.
    Single,
    /// `--shard-index`/`--shard-count` (or `SYNTHGEN_SHARD_INDEX`/`SYNTHGEN_SHARD_COUNT`).
    Flags,
    /// A Slurm job array (`SLURM_ARRAY_TASK_ID` and its count or range).
    SlurmArray,
    /// A Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`, count from `--shard-count`).
    KubernetesIndexedJob,
}

/// Task `index` of `count`: it owns the sequences `s` with `s % count == index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskAssignment {
    index: u32,
    count: u32,
    source: TaskSource,
}

/// Environment variables read by [`TaskAssignment::resolve`].
pub mod env {
    /// Slurm: this task's array index.
    pub const SLURM_ARRAY_TASK_ID: &str = "SLURM_ARRAY_TASK_ID";
    /// Slurm: number of tasks in the array.
    pub const SLURM_ARRAY_TASK_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
    /// Slurm: lowest array index.
    pub const SLURM_ARRAY_TASK_MIN: &str = "SLURM_ARRAY_TASK_MIN";
    /// Slurm: highest array index.
    pub const SLURM_ARRAY_TASK_MAX: &str = "SLURM_ARRAY_TASK_MAX";
    /// Slurm: step between array indices (`--array=0-30:10`).
    pub const SLURM_ARRAY_TASK_STEP: &str = "SLURM_ARRAY_TASK_STEP";
    /// Kubernetes Indexed Job: this pod's completion index.
    pub const JOB_COMPLETION_INDEX: &str = "JOB_COMPLETION_INDEX";
}

impl TaskAssignment {
    /// Task `index` of `count`; errors unless `count >= 1` and `index < count`.
    pub fn new(index: u32, count: u32) -> Result<Self, DatasetError> {
        Self::checked(index, count, TaskSource::Flags, "--shard-index/--shard-count")
    }

    /// The single task that renders everything.
    pub fn single() -> Self {
        TaskAssignment { index: 0, count: 1, source: TaskSource::Single }
    }

    fn checked(index: u32, count: u32, source: TaskSource, origin: &str) -> Result<Self, DatasetError> {
        if count == 0 {
            return Err(DatasetError::BadTask { detail: format!("{origin}: the task count is 0, expected at least 1") });
        }
        if index >= count {
            let detail = format!("{origin}: task index {index} is not below the task count {count} (indices run 0..{count})");
            return Err(DatasetError::BadTask { detail });
        }
        Ok(TaskAssignment { index, count, source })
    }

    /// Resolves the assignment of this process, in this order:
    ///
    /// 1. `index` and `count` given (flags): used as they are; one without the other is an
    ///    error unless a scheduler variable supplies the index.
    /// 2. `SLURM_ARRAY_TASK_ID` set: the index is `(ID - MIN) / STEP` and the count
    ///    `SLURM_ARRAY_TASK_COUNT`, or `(MAX - MIN) / STEP + 1` when COUNT is missing
    ///    (so `--array=1-8` and `--array=0-70:10` work). A flag `count`, when given, must agree.
    /// 3. `JOB_COMPLETION_INDEX` set: the index; `count` (the Job's `completions`) is required.
    /// 4. Nothing set: the single task.
    ///
    /// `var` looks up an environment variable (`|name| std::env::var(name).ok()` in the
    /// binary; a map in tests).
    pub fn resolve(index: Option<u32>, count: Option<u32>, var: impl Fn(&str) -> Option<String>) -> Result<Self, DatasetError> {
        if let (Some(index), Some(count)) = (index, count) {
            return Self::new(index, count);
        }
        if index.is_some() {
            let detail = "--shard-index was given without --shard-count".to_owned();
            return Err(DatasetError::BadTask { detail });
        }
        let number = |name: &str| -> Result<Option<u32>, DatasetError> {
            var(name)
                .map(|text| {
                    text.trim()
                        .parse::<u32>()
                        .map_err(|_| DatasetError::BadTask { detail: format!("environment variable {name}={text:?} is not a non-negative integer") })
                })
                .transpose()
        };
        if let Some(id) = number(env::SLURM_ARRAY_TASK_ID)? {
            return Self::from_slurm(id, count, &number);
        }
        if let Some(job_index) = number(env::JOB_COMPLETION_INDEX)? {
            let Some(count) = count else {
                let detail = format!(
                    "{} is set ({job_index}) but the number of completions is not: pass --shard-count N \
                     (or set SYNTHGEN_SHARD_COUNT) equal to the Job's spec.completions",
                    env::JOB_COMPLETION_INDEX
                );
                return Err(DatasetError::BadTask { detail });
            };
            return Self::checked(job_index, count, TaskSource::KubernetesIndexedJob, env::JOB_COMPLETION_INDEX);
        }
        if count.is_some() {
            let detail = "--shard-count was given without --shard-index, and neither SLURM_ARRAY_TASK_ID nor \
                          JOB_COMPLETION_INDEX is set"
                .to_owned();
            return Err(DatasetError::BadTask { detail });
        }
        Ok(Self::single())
    }

    fn from_slurm(id: u32, count_flag: Option<u32>, number: &dyn Fn(&str) -> Result<Option<u32>, DatasetError>) -> Result<Self, DatasetError> {
        let bad = |detail: String| DatasetError::BadTask { detail };
        let min = number(env::SLURM_ARRAY_TASK_MIN)?.unwrap_or(0);
        let step = number(env::SLURM_ARRAY_TASK_STEP)?.unwrap_or(1);
        if step == 0 {
            return Err(bad(format!("{} is 0", env::SLURM_ARRAY_TASK_STEP)));
        }
        if id < min || (id - min) % step != 0 {
            return Err(bad(format!(
                "SLURM_ARRAY_TASK_ID={id} is not MIN + k*STEP with MIN={min}, STEP={step}; use a range array \
                 (--array=0-N or A-B:S), or pass --shard-index/--shard-count"
            )));
        }
        let index = (id - min) / step;
        let from_range = number(env::SLURM_ARRAY_TASK_MAX)?.map(|max| {
            if max < min {
                Err(bad(format!("SLURM_ARRAY_TASK_MAX={max} is below SLURM_ARRAY_TASK_MIN={min}")))
            } else {
                Ok((max - min) / step + 1)
            }
        });
        let from_range = from_range.transpose()?;
        let count = match (number(env::SLURM_ARRAY_TASK_COUNT)?, from_range) {
            (Some(count), Some(range)) if count != range => {
                return Err(bad(format!(
                    "SLURM_ARRAY_TASK_COUNT={count} but MIN..MAX by STEP spans {range} indices: the array is \
                     not a plain range (e.g. --array=0,3,7); use a range, or pass --shard-index/--shard-count"
                )))
            }
            (Some(count), _) | (None, Some(count)) => count,
            (None, None) => match count_flag {
                Some(count) => count,
                None => {
                    return Err(bad("SLURM_ARRAY_TASK_ID is set but neither SLURM_ARRAY_TASK_COUNT nor SLURM_ARRAY_TASK_MAX is; \
                         pass --shard-count"
                        .to_owned()))
                }
            },
        };
        if let Some(flag) = count_flag {
            if flag != count {
                return Err(bad(format!("--shard-count is {flag} but the Slurm array has {count} tasks")));
            }
        }
        Self::checked(index, count, TaskSource::SlurmArray, "SLURM_ARRAY_TASK_ID")
    }

    /// This task's index, `0..count`.
    pub fn index(&self) -> u32 {
        self.index
    }

    /// Number of tasks.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Where the assignment came from.
    pub fn source(&self) -> TaskSource {
        self.source
    }

    /// Whether this task owns `sequence`.
    pub fn owns(&self, sequence: u32) -> bool {
        sequence % self.count == self.index
    }

    /// The sequences of `plan` this task owns, ascending.
    pub fn sequences(&self, plan: &DatasetPlan) -> impl Iterator<Item = u32> {
        (self.index..plan.sequences()).step_by(self.count as usize)
    }
}

impl fmt::Display for TaskAssignment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let from = match self.source {
            TaskSource::Single => "single task",
            TaskSource::Flags => "from --shard-index/--shard-count",
            TaskSource::SlurmArray => "from the Slurm array",
            TaskSource::KubernetesIndexedJob => "from the Kubernetes Indexed Job",
        };
        write!(f, "task {} of {} ({from})", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fractional_counts_must_be_whole() {
        assert_eq!(parse_frames("2.5k").unwrap(), 2500);
        assert_eq!(parse_frames("1.25M").unwrap(), 1_250_000);
        assert!(parse_frames("2.5").is_err());
        assert!(parse_frames("1.0001k").is_err());
        assert!(parse_frames("1.k").is_err());
    }
}
