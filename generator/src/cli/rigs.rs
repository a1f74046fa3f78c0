//! `synthgen rigs`: list the camera-rig presets and print a rig in the rig file format.

use std::io::Write;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use nalgebra::Isometry3;
use synthgen::render::camera::{blender_camera, BlenderError};
use synthgen::rig::{self, field_of_view, Rig, DEFAULT_PRESET};

/// See the built-in camera rigs, or check and print a rig file.
///
/// To make a custom rig, start from a preset:
/// `synthgen rigs show stereo-headset > my-rig.toml`, edit it, and check it with
/// `synthgen rigs show my-rig.toml`.
#[derive(Debug, Args)]
pub struct RigsArgs {
    #[command(subcommand)]
    command: RigsCommand,
}

#[derive(Debug, Subcommand)]
enum RigsCommand {
    /// List the presets with their cameras, resolutions and fields of view.
    List,
    /// Print a rig (a preset name or a .toml/.json rig file) in the rig file format.
    ///
    /// A file is validated first, so this also checks a hand-written rig.
    Show {
        /// Preset name (see `synthgen rigs list`) or path of a rig file.
        rig: String,
        /// Print JSON instead of TOML.
        #[arg(long)]
        json: bool,
        /// Print, as JSON, the Blender camera settings that render each camera exactly,
        /// for the head at rest (head frame = world frame).
        #[arg(long, conflicts_with = "json")]
        blender: bool,
    },
}

pub fn run(args: RigsArgs) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match args.command {
        RigsCommand::List => {
            for preset in rig::presets() {
                let rig = preset.rig();
                let default = if preset.name == DEFAULT_PRESET { " (default)" } else { "" };
                writeln!(out, "{}{default}: {}", preset.name, preset.description)?;
                write_cameras(&mut out, &rig)?;
            }
        }
        RigsCommand::Show { rig, json, blender } => {
            let rig = rig::resolve(&rig)?;
            if blender {
                let cameras = rig
                    .cameras()
                    .iter()
                    .map(|camera| {
                        let world_from_camera = rig.world_from_camera(camera, &Isometry3::identity());
                        Ok(serde_json::json!({
                            "camera": camera.name(),
                            "blender": blender_camera(camera, &world_from_camera)?,
                        }))
                    })
                    .collect::<Result<Vec<_>, BlenderError>>()?;
                writeln!(out, "{}", serde_json::to_string_pretty(&cameras)?)?;
            } else if json {
                writeln!(out, "{}", serde_json::to_string_pretty(&rig)?)?;
            } else {
                let text = toml::to_string(&rig).context("writing the rig as TOML")?;
                write!(out, "{TOML_HEADER}{text}")?;
            }
        }
    }
    Ok(())
}

/// Explains the file format at the top of `rigs show` output, so an edited copy documents
/// itself.
const TOML_HEADER: &str = "\
# synthgen camera rig. Check an edited copy with `synthgen rigs show FILE`.
# mounting: head_mounted (poses in the head frame) or static (poses in the world frame).
# Frames: x right, y down, z forward (OpenCV); metres.
# model: pinhole or fisheye_equidistant (r = f*theta; needs intrinsics.fov_max_deg, the
#   opening angle of the image circle in degrees).
# intrinsics: pixels, pixel centres at integer coordinates (image centre = ((w-1)/2, (h-1)/2)).
# rig_from_camera: rotation rows (its columns are the camera axes in the rig frame) and the
#   camera centre; p_rig = rotation * p_camera + translation.

";

fn write_cameras(out: &mut impl Write, rig: &Rig) -> std::io::Result<()> {
    writeln!(out, "  mounting: {}, {} cameras", rig.mounting(), rig.cameras().len())?;
    for camera in rig.cameras() {
        let k = camera.intrinsics();
        let (h, v) = field_of_view(camera);
        writeln!(
            out,
            "    {:<12} {:<20} {:>4}x{:<4} fov {:>5.1}° x {:>5.1}°",
            camera.name(),
            camera.model().name(),
            k.width,
            k.height,
            h.to_degrees(),
            v.to_degrees()
        )?;
    }
    Ok(())
}
