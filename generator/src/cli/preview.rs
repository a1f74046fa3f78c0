//! `synthgen preview DIR --out sheet.png`: a contact sheet of a rendered dataset.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use dataset_spec::{list_shards, shard_path, DatasetManifest, ShardReader, SHARDS_DIR};

use synthgen::preview::{contact_sheet, Tile};

/// Draw a few frames of a rendered dataset, every camera side by side, with the labels over
/// the pixels: mask tint (blue left, orange right), the 2D skeleton, keypoints green where
/// visible and red where occluded; or, with --raw, the images as rendered.
#[derive(Debug, Args)]
pub struct PreviewArgs {
    /// The dataset directory.
    dir: PathBuf,
    /// The image to write: PNG, or JPEG by the extension `.jpg`.
    #[arg(long)]
    out: PathBuf,
    /// The images as rendered, without the labels drawn over them.
    #[arg(long)]
    raw: bool,
    /// Frames to show, spread evenly over the shards present.
    #[arg(long, default_value_t = 4)]
    frames: usize,
}

pub fn run(args: PreviewArgs) -> Result<()> {
    let manifest = DatasetManifest::read(&args.dir).with_context(|| format!("reading the dataset {}", args.dir.display()))?;
    let listing = list_shards(&args.dir, &manifest.counts)?;
    let shards: Vec<PathBuf> = listing.shards.iter().map(|&(sequence, _)| shard_path(&args.dir, sequence)).collect();
    if shards.is_empty() || args.frames == 0 {
        bail!("nothing to preview: {} holds no shards (or --frames is 0)", args.dir.join(SHARDS_DIR).display());
    }
    // Fewer frames than shards: one frame from each of evenly spaced shards; else a few
    // evenly spaced frames from every shard.
    let (picked, per_shard): (Vec<&PathBuf>, usize) = match args.frames <= shards.len() {
        true => ((0..args.frames).map(|i| &shards[i * shards.len() / args.frames]).collect(), 1),
        false => (shards.iter().collect(), args.frames.div_ceil(shards.len())),
    };
    let mut samples = Vec::new();
    for shard in picked {
        let all: Vec<_> = ShardReader::open(shard)?.collect::<Result<_, _>>().with_context(|| format!("reading {}", shard.display()))?;
        let stride = (all.len() / per_shard).max(1);
        samples.extend(all.into_iter().step_by(stride).take(per_shard));
    }
    samples.truncate(args.frames);
    if samples[0].members().all(|(m, _)| m.camera().is_none()) {
        bail!("{} has labels only (rendered with --labels-only): there are no images to preview", args.dir.display());
    }
    let sheet = contact_sheet(&samples, if args.raw { Tile::Raw } else { Tile::Labelled })?;
    sheet.save(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    println!("{}: {} frames, {}×{} px", args.out.display(), samples.len(), sheet.width(), sheet.height());
    Ok(())
}
