//! `synthgen stats DIR --out stats.png [--json]`: what a dataset holds, in one figure.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use synthgen::dataset::default_threads;
use synthgen::dataset::stats::{dataset_stats, figure, selected_shards, DatasetStats, ShardSelection, CONTACT_DISTANCE_M};

use super::progress::frames_bar;

/// The flags of `synthgen stats` (its help is the `Stats` command's doc in `cli/mod.rs`).
#[derive(Debug, Args)]
pub struct StatsArgs {
    /// The dataset directory (holding dataset.json and shardindex.json).
    dir: PathBuf,
    /// The PNG figure to write (atomically: a temporary file renamed over it).
    #[arg(long, required_unless_present = "json")]
    out: Option<PathBuf>,
    /// Print the statistics (every count, and the rates) as JSON on stdout instead of the
    /// text summary.
    #[arg(long)]
    json: bool,
    /// Only the shards of this split (splits/NAME.json, e.g. train or test).
    #[arg(long, value_name = "NAME")]
    split: Option<String>,
    /// Threads reading shards (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

pub fn run(args: StatsArgs) -> Result<()> {
    let start = Instant::now();
    let selection = args.split.clone().map_or(ShardSelection::All, ShardSelection::Split);
    let context = || format!("statistics of {}", args.dir.display());
    let (_, _, shards) = selected_shards(&args.dir, &selection).with_context(context)?;
    let bar = frames_bar(shards.iter().map(|e| e.nsamples).sum(), "counting labels");
    let stats = dataset_stats(&args.dir, &selection, args.threads.unwrap_or_else(default_threads), &|| bar.inc(1)).with_context(context)?;
    bar.finish_and_clear();
    let title = match &args.split {
        Some(split) => format!("{} (split {split})", args.dir.display()),
        None => args.dir.display().to_string(),
    };
    let written = match &args.out {
        Some(out) => Some((out, figure::write_png(&stats, &title, out).with_context(|| format!("writing {}", out.display()))?)),
        None => None,
    };
    // Written, not println!'d: a closed pipe (`… | head`) is an error main treats as success.
    let mut out = std::io::stdout().lock();
    if args.json {
        let text = serde_json::to_string_pretty(&stats.to_json())?;
        writeln!(out, "{text}")?;
        return Ok(());
    }
    write_summary(&mut out, &stats, start.elapsed().as_secs_f64())?;
    if let Some((path, (width, height))) = written {
        writeln!(out, "wrote {} ({width}×{height} px)", path.display())?;
    }
    Ok(())
}

fn write_summary(out: &mut impl Write, stats: &DatasetStats, seconds: f64) -> std::io::Result<()> {
    let rates = stats.rates();
    let pct = |share: f64| format!("{:.1}%", 100.0 * share);
    writeln!(out, "{} frames in {} shards, {} cameras ({seconds:.1} s)", stats.frames, stats.shards, stats.cameras.len())?;
    for (c, camera) in rates.cameras.iter().enumerate() {
        writeln!(
            out,
            "  cam{c} {}: keypoints visible {} (left hand) {} (right), hand in view {} {}",
            camera.name,
            pct(camera.visible_mean[0]),
            pct(camera.visible_mean[1]),
            pct(camera.bbox_present[0]),
            pct(camera.bbox_present[1])
        )?;
    }
    writeln!(
        out,
        "  arms pushed apart in {} of the frames (largest {:.1} mm); hands in contact (closest vertices under {} mm) in {}",
        pct(rates.push),
        stats.push.max_m * 1e3,
        CONTACT_DISTANCE_M * 1e3,
        pct(rates.contact)
    )?;
    let environments: Vec<String> = stats.scene.environments.iter().map(|(id, n)| format!("{id} {n}")).collect();
    writeln!(out, "  environment maps (frames): {}", environments.join(", "))?;
    writeln!(out, "  sleeves in {} of the frames", pct(rates.sleeve))?;
    let beyond: Vec<String> = stats
        .joint_angles
        .iter()
        .filter(|j| j.beyond_limits.iter().sum::<u64>() > 0)
        .map(|j| format!("{} {} (left {}, right {})", j.joint, j.dof, j.beyond_limits[0], j.beyond_limits[1]))
        .collect();
    match beyond.is_empty() {
        true => writeln!(out, "  every joint angle within its limits"),
        false => writeln!(out, "  joint angles beyond their limits: {}", beyond.join(", ")),
    }
}
