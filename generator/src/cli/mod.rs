//! The command line: raw flags per subcommand, turned into library calls.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod assets;
mod blender;
mod hdri;
mod index;
#[cfg(feature = "model")]
mod model;
mod poses;
mod preview;
mod progress;
mod refine;
mod render;
mod rigs;
mod split;
mod stats;
mod verify;

/// Synthetic egocentric two-hand dataset generator and its reference model.
#[derive(Debug, Parser)]
#[command(name = "synthgen", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Bake, inspect and export the hand templates.
    Assets(assets::AssetsArgs),
    /// Make and list the key poses.
    Poses(poses::PosesArgs),
    /// Camera rigs: list the presets, print or check a rig file.
    Rigs(rigs::RigsArgs),
    /// Find or install Blender (bpy 4.5) and show what it ships.
    Blender(blender::BlenderArgs),
    /// Environment maps: fetch Poly Haven's for `render --hdri-dir`.
    Hdri(hdri::HdriArgs),
    /// Remove self- and hand–hand penetration from OBJ meshes (ARAP refinement).
    Refine(refine::RefineArgs),
    /// Build shardindex.json from the shards present and report what is missing.
    Index(index::IndexArgs),
    /// Verify a dataset: checksums, samples, images, arrays, labels.
    Verify(verify::VerifyArgs),
    /// Split a dataset into train and test by whole sequences.
    Split(split::SplitArgs),
    /// Generate a dataset (`--labels-only`: the labels without images, no Blender).
    Render(render::RenderArgs),
    /// Draw a few rendered frames with their labels over the pixels (a contact sheet).
    Preview(preview::PreviewArgs),
    /// Statistics of a dataset's labels in one figure (joint angles, wrists, visibility, contact, scene).
    ///
    /// The figure (--out, PNG): joint-angle histograms against the joint limits, wrist
    /// positions in each camera's image (heat maps), keypoint visibility per camera and hand,
    /// bounding-box sizes, environment map use and sleeves, the arm push, the closest distance
    /// between the hands (contact: under 5 mm), skin tone. --json prints the same counts and
    /// their rates as JSON.
    ///
    /// Reads only the labels (json and verts.npy; no image is decoded), streaming the shards of
    /// shardindex.json (or of --split) sample by sample on several threads, so memory stays
    /// bounded however many frames there are. A shard that cannot be read stops it, named, and
    /// no figure is written.
    Stats(stats::StatsArgs),
    /// Train, evaluate and inspect the bundled Spectral Graphormer.
    #[cfg(feature = "model")]
    Model(model::ModelArgs),
}

/// A failure with an exit status of its own instead of 1, for outcomes a script must tell
/// apart from an error (e.g. `refine`'s meshes written but still penetrating).
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct Exit {
    pub status: u8,
    pub message: String,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Assets(args) => assets::run(args),
        Command::Poses(args) => poses::run(args),
        Command::Rigs(args) => rigs::run(args),
        Command::Blender(args) => blender::run(args),
        Command::Hdri(args) => hdri::run(args),
        Command::Refine(args) => refine::run(args),
        Command::Index(args) => index::run(args),
        Command::Verify(args) => verify::run(args),
        Command::Split(args) => split::run(args),
        Command::Render(args) => render::run(args),
        Command::Preview(args) => preview::run(args),
        Command::Stats(args) => stats::run(args),
        #[cfg(feature = "model")]
        Command::Model(args) => model::run(args),
    }
}
