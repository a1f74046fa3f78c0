//! Records the git revision the binary is built from (`SYNTHGEN_GIT_REVISION`, written into
//! every dataset.json). An explicit `SYNTHGEN_GIT_REVISION` in the build environment wins
//! (builds from a source archive); without git or a checkout nothing is set.

use std::path::Path;
use std::process::Command;

fn main() {
    println!("cargo:rerun-if-env-changed=SYNTHGEN_GIT_REVISION");
    if std::env::var_os("SYNTHGEN_GIT_REVISION").is_some() {
        return;
    }
    let git = |args: &[&str]| {
        let out = Command::new("git").args(args).output().ok()?;
        out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
    };
    let (Some(revision), Some(git_dir)) = (git(&["rev-parse", "HEAD"]), git(&["rev-parse", "--absolute-git-dir"])) else {
        return;
    };
    // Rebuild when HEAD moves: HEAD itself, the branch it names, and packed refs.
    // (Only files that exist: a missing one would rerun this script on every build.)
    let git_dir = Path::new(&git_dir);
    let branch = git(&["symbolic-ref", "-q", "HEAD"]).map(|b| git_dir.join(b));
    for file in [Some(git_dir.join("HEAD")), branch, Some(git_dir.join("packed-refs"))].into_iter().flatten() {
        if file.is_file() {
            println!("cargo:rerun-if-changed={}", file.display());
        }
    }
    println!("cargo:rustc-env=SYNTHGEN_GIT_REVISION={revision}");
}
