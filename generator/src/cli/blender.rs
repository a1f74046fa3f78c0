//! `synthgen blender`: find or install Blender and say what was found.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use synthgen::render::Provisioner;

/// Find Blender (installing `bpy` 4.5 into the user cache when none is found) and print its
/// version, data files and the HDRIs it ships.
///
/// Run it once on a new machine (or in CI) to install Blender before rendering.
#[derive(Debug, Args)]
pub struct BlenderArgs {
    /// A Blender 4.5 executable, or a Python with the `bpy` 4.5 module, to use instead of
    /// synthgen's own installation.
    #[arg(long, env = "SYNTHGEN_BLENDER", value_name = "PATH")]
    pub blender: Option<PathBuf>,
}

pub fn run(args: BlenderArgs) -> Result<()> {
    let provisioner = Provisioner::new(args.blender)?;
    let blender = provisioner.provide(&mut |line| eprintln!("{line}"))?;
    let info = blender.probe()?;
    let script = provisioner.worker_script()?;
    println!("blender: {}", blender.program().display());
    println!("version: {}", info.version);
    println!("datafiles: {}", info.datafiles.display());
    println!("worker script: {}", script.display());
    let hdris = info.studio_hdris().context("listing the HDRIs Blender ships")?;
    println!("bundled HDRIs ({}):", hdris.len());
    for hdri in hdris {
        println!("  {}", hdri.display());
    }
    Ok(())
}
