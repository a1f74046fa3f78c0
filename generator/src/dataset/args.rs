//! The dataset flags of `synthgen render`, as a clap [`Args`] group the render command
//! flattens (`#[command(flatten)] dataset: DatasetArgs`). They are raw flags; turn them into
//! the validated [`DatasetPlan`], [`TaskAssignment`] and [`ResumeCheck`] before any work.

use clap::{Args, ValueEnum};

use super::{parse_frames, DatasetError, DatasetPlan, ResumeCheck, TaskAssignment};

/// Default frames per sequence (and shard), as in the paper's 1000-frame sequences.
pub const DEFAULT_SEQUENCE_LENGTH: u32 = 1000;

/// Size of the dataset, this task's share of it, and how resuming checks finished shards.
#[derive(Clone, Debug, Args)]
pub struct DatasetArgs {
    /// Total frames of the dataset: a count with an optional suffix k (10^3), M (10^6) or
    /// G (10^9), e.g. 200, 10k, 2.5k, 1M.
    #[arg(long, value_parser = frames_value)]
    pub frames: u64,

    /// Frames per sequence; one sequence is one shard. The last sequence may be shorter.
    #[arg(long, default_value_t = DEFAULT_SEQUENCE_LENGTH)]
    pub sequence_length: u32,

    /// Render only the sequences s with s % shard-count == shard-index. Without it, the
    /// index comes from SLURM_ARRAY_TASK_ID (Slurm job arrays) or JOB_COMPLETION_INDEX
    /// (Kubernetes Indexed Jobs); with neither, one task renders everything.
    #[arg(long, env = "SYNTHGEN_SHARD_INDEX")]
    pub shard_index: Option<u32>,

    /// Number of tasks sharing the dataset. Needed with --shard-index and with
    /// JOB_COMPLETION_INDEX (set it to the Job's completions); read from the array
    /// under Slurm.
    #[arg(long, env = "SYNTHGEN_SHARD_COUNT")]
    pub shard_count: Option<u32>,

    /// How a resumed run checks the shards already present before skipping them.
    #[arg(long, value_enum, default_value_t = ResumeCheckArg::Full)]
    pub resume_check: ResumeCheckArg,
}

/// `--resume-check` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ResumeCheckArg {
    /// Read every present shard whole (tar framing, keys, sample count; MD5 and size
    /// against shardindex.json where it lists the shard).
    Full,
    /// Check only the size against shardindex.json where listed; trust the atomic rename
    /// elsewhere. For huge shared directories where reading everything back is too slow.
    Size,
}

fn frames_value(text: &str) -> Result<u64, String> {
    parse_frames(text).map_err(|e| e.to_string())
}

impl DatasetArgs {
    /// The validated plan (frames cut into sequences).
    pub fn plan(&self) -> Result<DatasetPlan, DatasetError> {
        DatasetPlan::new(self.frames, self.sequence_length)
    }

    /// This process's task, from the flags or the scheduler's environment variables.
    pub fn assignment(&self) -> Result<TaskAssignment, DatasetError> {
        TaskAssignment::resolve(self.shard_index, self.shard_count, |name| std::env::var(name).ok())
    }

    /// The resume check to use.
    pub fn resume_check(&self) -> ResumeCheck {
        match self.resume_check {
            ResumeCheckArg::Full => ResumeCheck::Full,
            ResumeCheckArg::Size => ResumeCheck::Size,
        }
    }
}
