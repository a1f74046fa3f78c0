//! Records the git revision the binary is built from (`SYNTHGEN_GIT_REVISION`, written into
//! every dataset.json). An explicit `SYNTHGEN_GIT_REVISION` in the build environment wins
//! (builds from a source archive); without git or a checkout nothing is set.
//!
//! With the `tch` feature it also gives the binary an rpath to the libtorch it links, which
//! torch-sys gives only its own wrapper library, so that `synthgen` runs without
//! `LD_LIBRARY_PATH`.

use std::path::Path;
use std::process::Command;

fn main() {
    if std::env::var_os("CARGO_FEATURE_TCH").is_some() {
        link_libtorch_rpath();
    }
    record_git_revision();
}

/// libtorch's library directory as torch-sys finds it: `$LIBTORCH/lib`, else the `torch`
/// package of the `python3` on `PATH` (`LIBTORCH_USE_PYTORCH`).
fn link_libtorch_rpath() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=PATH");
    let lib = match std::env::var_os("LIBTORCH") {
        Some(root) => Some(Path::new(&root).join("lib").display().to_string()),
        None => Command::new("python3")
            .args(["-c", "import os, torch; print(os.path.join(os.path.dirname(torch.__file__), 'lib'))"])
            .output()
            .ok()
            .filter(|out| out.status.success())
            .map(|out| String::from_utf8_lossy(&out.stdout).trim().to_owned()),
    };
    if let Some(lib) = lib {
        println!("cargo:rustc-link-arg-bins=-Wl,-rpath,{lib}");
    }
}

fn record_git_revision() {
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
