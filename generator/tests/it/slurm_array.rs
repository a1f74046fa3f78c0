//! Scale-out on Slurm, for real: `tests/slurm/run_array_test.sh` starts a one-node Slurm
//! cluster on this machine (installing slurm-wlm and munge with apt-get when missing),
//! renders a tiny labels-only dataset as a 4-task job array through
//! `scripts/slurm/render.sbatch` into one shared directory, and checks it is byte-identical
//! to the same dataset made by one local process.
//!
//! The script needs root (it starts munged, slurmctld and slurmd). As any other user this
//! test says so and does nothing; CI runs as root.

use std::path::Path;
use std::process::Command;

#[test]
fn a_slurm_job_array_writes_the_same_dataset_as_one_process() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("not run: the Slurm array test starts Slurm daemons and needs root");
        return;
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let output =
        Command::new("bash").arg(repo.join("tests/slurm/run_array_test.sh")).env("SYNTHGEN", env!("CARGO_BIN_EXE_synthgen")).output().unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "the Slurm array test failed:\n{log}");
    assert!(log.contains("made identical datasets"), "{log}");
}
