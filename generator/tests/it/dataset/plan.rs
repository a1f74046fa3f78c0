//! `--frames` parsing, sequence planning and task assignment.

use std::collections::HashMap;

use synthgen::dataset::{parse_frames, DatasetPlan, TaskAssignment, TaskSource};

#[test]
fn frames_accept_counts_and_suffixes() {
    for (text, frames) in [("200", 200), ("10k", 10_000), ("10K", 10_000), ("1M", 1_000_000), ("2.5k", 2500), ("1_000", 1000), ("3G", 3_000_000_000)]
    {
        assert_eq!(parse_frames(text).unwrap(), frames, "{text}");
    }
}

#[test]
fn frames_refuse_zero_and_garbage_with_a_clear_message() {
    for text in ["0", "0k", "", "abc", "-5", "1.5", "10m", "k", "1e6", "1 000", "99999999999999999999999"] {
        let error = parse_frames(text).unwrap_err().to_string();
        assert!(error.contains(&format!("{text:?}")) && error.contains("expected"), "{text}: {error}");
    }
}

#[test]
fn plan_cuts_frames_into_sequences_with_a_short_last_one() {
    let plan = DatasetPlan::new(2500, 1000).unwrap();
    assert_eq!(plan.sequences(), 3);
    assert_eq!((0..4).map(|s| plan.frames_in(s)).collect::<Vec<_>>(), [Some(1000), Some(1000), Some(500), None]);
    assert_eq!(plan.first_frame(2), 2000);
    assert_eq!(DatasetPlan::new(3000, 1000).unwrap().frames_in(2), Some(1000));
    assert!(DatasetPlan::new(10, 0).is_err());
}

#[test]
fn tasks_partition_the_sequences_exactly() {
    for (sequences, tasks) in [(1u32, 1u32), (10, 3), (7, 7), (3, 5), (1000, 16)] {
        let plan = DatasetPlan::new(u64::from(sequences) * 4, 4).unwrap();
        let mut owner = vec![None; sequences as usize];
        for index in 0..tasks {
            let task = TaskAssignment::new(index, tasks).unwrap();
            for sequence in task.sequences(&plan) {
                assert!(task.owns(sequence));
                assert_eq!(owner[sequence as usize].replace(index), None, "sequence {sequence} has two owners");
            }
        }
        assert!(owner.iter().all(Option::is_some), "{sequences} sequences over {tasks} tasks left one unowned");
    }
}

fn resolve(index: Option<u32>, count: Option<u32>, vars: &[(&str, &str)]) -> Result<TaskAssignment, String> {
    let vars: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    TaskAssignment::resolve(index, count, |name| vars.get(name).cloned()).map_err(|e| e.to_string())
}

#[test]
fn tasks_come_from_flags_slurm_or_kubernetes() {
    let t = resolve(Some(2), Some(4), &[("SLURM_ARRAY_TASK_ID", "0")]).unwrap();
    assert_eq!((t.index(), t.count(), t.source()), (2, 4, TaskSource::Flags));
    let t = resolve(
        None,
        None,
        &[("SLURM_ARRAY_TASK_ID", "3"), ("SLURM_ARRAY_TASK_COUNT", "4"), ("SLURM_ARRAY_TASK_MIN", "0"), ("SLURM_ARRAY_TASK_MAX", "3")],
    )
    .unwrap();
    assert_eq!((t.index(), t.count(), t.source()), (3, 4, TaskSource::SlurmArray));
    // --array=1-8 without COUNT: the index is relative to MIN.
    let t = resolve(None, None, &[("SLURM_ARRAY_TASK_ID", "8"), ("SLURM_ARRAY_TASK_MIN", "1"), ("SLURM_ARRAY_TASK_MAX", "8")]).unwrap();
    assert_eq!((t.index(), t.count()), (7, 8));
    // --array=0-30:10
    let t = resolve(
        None,
        None,
        &[("SLURM_ARRAY_TASK_ID", "20"), ("SLURM_ARRAY_TASK_MIN", "0"), ("SLURM_ARRAY_TASK_MAX", "30"), ("SLURM_ARRAY_TASK_STEP", "10")],
    )
    .unwrap();
    assert_eq!((t.index(), t.count()), (2, 4));
    let t = resolve(None, Some(5), &[("JOB_COMPLETION_INDEX", "4")]).unwrap();
    assert_eq!((t.index(), t.count(), t.source()), (4, 5, TaskSource::KubernetesIndexedJob));
    let t = resolve(None, None, &[]).unwrap();
    assert_eq!((t.index(), t.count(), t.source()), (0, 1, TaskSource::Single));
}

#[test]
fn bad_task_values_are_clear_errors() {
    for (index, count, vars, needle) in [
        (Some(4), Some(4), &[][..], "not below the task count 4"),
        (Some(0), Some(0), &[][..], "task count is 0"),
        (Some(1), None, &[][..], "without --shard-count"),
        (None, Some(3), &[][..], "without --shard-index"),
        (None, None, &[("JOB_COMPLETION_INDEX", "2")][..], "pass --shard-count"),
        (None, Some(2), &[("JOB_COMPLETION_INDEX", "2")][..], "not below the task count 2"),
        (None, None, &[("SLURM_ARRAY_TASK_ID", "x1"), ("SLURM_ARRAY_TASK_COUNT", "4")][..], "SLURM_ARRAY_TASK_ID=\"x1\""),
        (None, None, &[("SLURM_ARRAY_TASK_ID", "1")][..], "neither SLURM_ARRAY_TASK_COUNT"),
        (
            None,
            None,
            &[("SLURM_ARRAY_TASK_ID", "7"), ("SLURM_ARRAY_TASK_COUNT", "3"), ("SLURM_ARRAY_TASK_MIN", "0"), ("SLURM_ARRAY_TASK_MAX", "7")][..],
            "not a plain range",
        ),
        (None, Some(3), &[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_COUNT", "4")][..], "--shard-count is 3"),
    ] {
        let error = resolve(index, count, vars).unwrap_err();
        assert!(error.contains(needle), "{index:?} {count:?} {vars:?}: {error}");
    }
}
