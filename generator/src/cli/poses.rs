//! `synthgen poses …`: make and list the key poses.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use synthgen::assets::{HandAsset, HandSide};
use synthgen::poses::{self, generate};

#[derive(Debug, Args)]
pub struct PosesArgs {
    #[command(subcommand)]
    pub command: PosesCommand,
}

#[derive(Debug, Subcommand)]
pub enum PosesCommand {
    /// Make the key pose set: the named poses plus samples spread over the
    /// joint limits (farthest-point sampling), each free of self-penetration.
    /// The same count and seed always give the same file.
    Generate(GenerateArgs),
    /// List the embedded key poses.
    List,
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Number of key poses (the paper uses 100).
    #[arg(long, default_value_t = 100)]
    count: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory; the set is written to DIR/key_poses.json.
    #[arg(long, default_value = "poses")]
    out: PathBuf,
}

pub fn run(args: PosesArgs) -> Result<()> {
    match args.command {
        PosesCommand::Generate(a) => {
            let hand = HandAsset::default_hand(HandSide::Right)?;
            let bar =
                ProgressBar::new(a.count as u64).with_style(ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} poses {per_sec} eta {eta}")?);
            bar.set_message("checking self-penetration");
            let set = generate::generate(&hand, a.count, a.seed, |done, _| bar.set_position(done as u64))?;
            bar.finish_and_clear();
            let path = a.out.join("key_poses.json");
            dataset_spec::write_atomic(&path, set.to_json().as_bytes()).with_context(|| format!("writing {}", path.display()))?;
            println!("wrote {} key poses to {}", set.poses.len(), path.display());
        }
        PosesCommand::List => {
            let set = poses::default_key_poses();
            for (i, p) in set.poses.iter().enumerate() {
                println!("{i:3}  {}", p.name);
            }
        }
    }
    Ok(())
}
