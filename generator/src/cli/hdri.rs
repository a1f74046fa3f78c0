//! `synthgen hdri fetch`: environment maps from Poly Haven for `render --hdri-dir`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rayon::prelude::*;

use synthgen::download::{Downloader, Fetched};
use synthgen::polyhaven::{self, RecordEntry};

#[derive(Debug, Args)]
pub struct HdriArgs {
    #[command(subcommand)]
    command: HdriCommand,
}

#[derive(Debug, Subcommand)]
enum HdriCommand {
    /// Download environment maps from Poly Haven (CC0) into a directory for `render --hdri-dir`:
    /// MD5- and size-verified, resumable (a second run downloads nothing), with a record of
    /// each map's source, authors and licence (polyhaven.json). `--count 480 --resolution 4k`
    /// is the paper's set.
    Fetch(FetchArgs),
}

#[derive(Debug, Args)]
struct FetchArgs {
    #[arg(long)]
    out: PathBuf,
    /// How many maps, the first by id (default: every listed map).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    count: Option<u64>,
    #[arg(long, value_enum, default_value_t = Resolution::K4)]
    resolution: Resolution,
    #[arg(long, value_enum, default_value_t = MapFormat::Exr)]
    format: MapFormat,
    /// Only maps of this Poly Haven category (e.g. `outdoor`, `indoor`, `studio`).
    #[arg(long)]
    category: Option<String>,
    /// Downloads at once.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=64))]
    jobs: u64,
    /// The API's address.
    #[arg(long, default_value = polyhaven::API)]
    api: String,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Resolution {
    #[value(name = "1k")]
    K1,
    #[value(name = "2k")]
    K2,
    #[value(name = "4k")]
    K4,
    #[value(name = "8k")]
    K8,
}

impl Resolution {
    fn key(self) -> &'static str {
        match self {
            Resolution::K1 => "1k",
            Resolution::K2 => "2k",
            Resolution::K4 => "4k",
            Resolution::K8 => "8k",
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum MapFormat {
    Hdr,
    Exr,
}

impl MapFormat {
    fn key(self) -> &'static str {
        match self {
            MapFormat::Hdr => "hdr",
            MapFormat::Exr => "exr",
        }
    }
}

pub fn run(args: HdriArgs) -> Result<()> {
    match args.command {
        HdriCommand::Fetch(args) => fetch(args),
    }
}

fn fetch(args: FetchArgs) -> Result<()> {
    let (resolution, format) = (args.resolution.key(), args.format.key());
    let downloader = Downloader::default();
    let mut maps = polyhaven::list(&downloader, &args.api, args.category.as_deref())?;
    maps.truncate(args.count.map_or(usize::MAX, |n| usize::try_from(n).unwrap_or(usize::MAX)));
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut record = polyhaven::read_record(&args.out)?;

    let bars = MultiProgress::new();
    let total = bars.add(ProgressBar::new(maps.len() as u64));
    total.set_style(
        ProgressStyle::with_template("maps [{bar:40}] {pos}/{len} {per_sec} eta {eta}").expect("the template is valid").progress_chars("=> "),
    );
    let pool = rayon::ThreadPoolBuilder::new().num_threads(args.jobs as usize).build().context("starting the download threads")?;
    let outcomes: Vec<_> = pool.install(|| {
        maps.into_par_iter()
            .map(|(id, listed)| {
                let bar = bars.insert_before(&total, crate::cli::progress::bytes_bar(0, "")).with_message(id.clone());
                let outcome = polyhaven::file(&downloader, &args.api, &id, listed, resolution, format)
                    .and_then(|map| Ok((downloader.fetch(&map.download(&args.out), &bar)?, map)));
                bar.finish_and_clear();
                bars.remove(&bar);
                total.inc(1);
                (id, outcome)
            })
            .collect()
    });
    total.finish_and_clear();

    let (mut downloaded, mut bytes, mut present, mut failed) = (0, 0, 0, Vec::new());
    for (id, outcome) in outcomes {
        match outcome {
            Ok((fetched, map)) => {
                match fetched {
                    Fetched::Present => present += 1,
                    Fetched::Downloaded { bytes: b, .. } => (downloaded, bytes) = (downloaded + 1, bytes + b),
                }
                record.insert(map.file_name.clone(), RecordEntry::new(&map));
            }
            Err(e) => failed.push(format!("{id}: {:#}", anyhow::Error::from(e))),
        }
    }
    let record_path = polyhaven::write_record(&args.out, &record)?;
    println!(
        "{}: {downloaded} maps downloaded ({}), {present} already present and verified; sources, authors and licences in {}",
        args.out.display(),
        indicatif::DecimalBytes(bytes),
        record_path.display()
    );
    if !failed.is_empty() {
        for line in &failed {
            eprintln!("failed: {line}");
        }
        bail!("{} of the maps failed (named above) and were not kept; run the command again to retry them", failed.len());
    }
    Ok(())
}
