//! `synthgen refine`: remove self- and hand–hand penetration from OBJ meshes.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{ensure, Result};
use clap::{Args, ValueEnum};

use handmesh::arap::ArapWeights;
use handmesh::separate::SeparationConfig;
use handmesh::{refine, weld_by_position, RefineConfig, TriMesh};
use nalgebra::Vector3;
use synthgen::assets::obj_io::{read_obj, write_mesh};

/// Refine meshes at inference: push penetrating vertices out of the surface
/// they are inside (the mesh itself, or any other input mesh) while an
/// as-rigid-as-possible term keeps each mesh's shape, then print the
/// penetration depth and intersection volume before and after.
///
/// Two meshes that share more than --gross-overlap cm³ are first moved apart
/// rigidly, each by half the shortest translation that removes nearly all of
/// it; pushing vertices out of so deep an overlap would only mangle them.
/// The result returned keeps every mesh within --max-edge-change and
/// --max-displacement of its (moved) input: when no such iterate is free of
/// penetration, the least penetrating one is written.
///
/// Meshes are read as OBJ in metres; vertices that share a position (UV
/// seams) are welded while refining, and each refined mesh is written with
/// its input's vertices in the input's order and its input's triangles
/// (positions and triangles only), so vertex i stays the template's vertex i.
/// A mesh open at the forearm cut is closed by a cap over each boundary loop
/// for the inside tests.
#[derive(Debug, Args)]
#[command(after_help = EXIT_STATUS)]
pub struct RefineArgs {
    /// Input OBJ files, comma-separated (one per hand, e.g. `left.obj,right.obj`).
    #[arg(long = "in", value_delimiter = ',', required = true)]
    inputs: Vec<PathBuf>,
    /// Output OBJ (or PLY) files, comma-separated, as many as inputs.
    #[arg(long = "out", value_delimiter = ',', required = true)]
    outputs: Vec<PathBuf>,
    /// Most detect-and-deform iterations.
    #[arg(long, default_value_t = RefineConfig::default().max_iterations)]
    max_iterations: usize,
    /// Edge weights of the ARAP term.
    #[arg(long, value_enum, default_value_t = Weights::Cotangent)]
    weights: Weights,
    /// Leave self-penetration alone and resolve only hand–hand penetration.
    #[arg(long)]
    no_self: bool,
    /// Shared volume (cm³) of two meshes above which they are moved apart rigidly first.
    #[arg(long, default_value_t = RefineConfig::default().separation.gross_overlap_cm3)]
    gross_overlap: f64,
    /// Largest mean relative edge-length change of a refined mesh.
    #[arg(long, default_value_t = RefineConfig::default().max_mean_edge_change)]
    max_edge_change: f64,
    /// Largest distance (m) a vertex may move beyond its mesh's rigid translation.
    #[arg(long, default_value_t = RefineConfig::default().max_displacement)]
    max_displacement: f64,
    /// Positions closer than this (m) are one vertex.
    #[arg(long, default_value_t = 1e-7)]
    weld_tolerance: f32,
    /// Print the report as JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Weights {
    Cotangent,
    Uniform,
}

pub fn run(args: RefineArgs) -> Result<()> {
    ensure!(
        args.inputs.len() == args.outputs.len(),
        "--in names {} files but --out names {}: give one output per input",
        args.inputs.len(),
        args.outputs.len()
    );
    for path in &args.outputs {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        ensure!(ext == "obj" || ext == "ply", "--out {}: expected an .obj or .ply file", path.display());
    }
    ensure!(args.weld_tolerance > 0.0, "--weld-tolerance must be positive, got {}", args.weld_tolerance);
    for (flag, value) in
        [("--gross-overlap", args.gross_overlap), ("--max-edge-change", args.max_edge_change), ("--max-displacement", args.max_displacement)]
    {
        ensure!(value >= 0.0, "{flag} must not be negative, got {value}");
    }
    let defaults = RefineConfig::default();
    let config = RefineConfig {
        max_iterations: args.max_iterations,
        weights: match args.weights {
            Weights::Cotangent => ArapWeights::Cotangent,
            Weights::Uniform => ArapWeights::Uniform,
        },
        self_collisions: !args.no_self,
        separation: SeparationConfig { gross_overlap_cm3: args.gross_overlap, ..defaults.separation },
        max_mean_edge_change: args.max_edge_change,
        max_displacement: args.max_displacement,
        ..defaults
    };
    let inputs = args.inputs.iter().map(|p| read_obj(p)).collect::<Result<Vec<_>, _>>()?;
    let (mut meshes, welded_of): (Vec<TriMesh>, Vec<Vec<u32>>) =
        inputs.iter().map(|input| weld_by_position(&input.positions, &input.triangles, args.weld_tolerance)).unzip();
    let report = refine(&mut meshes, &config).map_err(|e| {
        let path = args.inputs[e.mesh()].display().to_string();
        anyhow::Error::new(e).context(format!("refining {path}"))
    })?;
    for ((input, (mesh, welded_of)), path) in inputs.iter().zip(meshes.iter().zip(&welded_of)).zip(&args.outputs) {
        let positions = welded_of.iter().map(|&w| mesh.positions[w as usize]).collect();
        write_mesh(path, &TriMesh::new(positions, input.triangles.clone()), "refined by synthgen refine")?;
    }

    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        for (i, path) in args.inputs.iter().enumerate() {
            writeln!(out, "mesh {i}: {} ({} vertices)", path.display(), inputs[i].positions.len())?;
        }
        write!(out, "before:\n{}", report.before)?;
        for s in &report.separations {
            let t = Vector3::from(s.translation);
            let d = t.try_normalize(0.0).unwrap_or_default();
            writeln!(
                out,
                "meshes {}–{} share {:.1} cm³ (over {} cm³): moved {:.1} mm apart along ({:.2}, {:.2}, {:.2}), {:.2} cm³ left",
                s.a,
                s.b,
                s.shared_cm3,
                config.separation.gross_overlap_cm3,
                1e3 * t.norm(),
                d.x,
                d.y,
                d.z,
                s.residual_cm3
            )?;
        }
        write!(out, "after:\n{}", report.after)?;
        for (i, (t, d)) in report.translations.iter().zip(&report.distortion).enumerate() {
            let rigid = if *t == [0.0; 3] {
                String::new()
            } else {
                format!("moved ({:.1}, {:.1}, {:.1}) mm rigidly, then ", 1e3 * t[0], 1e3 * t[1], 1e3 * t[2])
            };
            writeln!(
                out,
                "mesh {i}: {rigid}edges changed {:.2} % on average (at most {:.1} %), vertices moved up to {:.2} mm",
                100.0 * d.mean_edge_change,
                100.0 * d.max_edge_change,
                d.max_displacement_mm
            )?;
        }
        let ending = if report.converged {
            "no vertex penetrates".to_owned()
        } else if report.bounded {
            format!(
                "distortion bound reached (mean edge change {} %, {} mm beyond the rigid move): the least penetrating iterate within it is kept, some vertices still penetrate",
                100.0 * config.max_mean_edge_change,
                1e3 * config.max_displacement
            )
        } else {
            "iteration budget reached, some vertices still penetrate".to_owned()
        };
        writeln!(out, "{} iterations, {ending}", report.iterations)?;
    }
    if !report.converged {
        out.flush()?;
        let outputs: Vec<String> = args.outputs.iter().map(|p| p.display().to_string()).collect();
        return Err(super::Exit {
            status: STILL_PENETRATES,
            message: format!(
                "the refined meshes still penetrate ({} vertices, up to {:.2} mm deep); written anyway to {}. To push further, raise --max-iterations{}",
                report.after.penetrating_vertices(),
                report.after.max_depth_mm(),
                outputs.join(", "),
                if report.bounded { ", --max-edge-change or --max-displacement" } else { "" }
            ),
        }
        .into());
    }
    Ok(())
}

/// Exit status when the outputs are written but still penetrate, as [`EXIT_STATUS`] says.
const STILL_PENETRATES: u8 = 3;
const EXIT_STATUS: &str = "Exit status: 0 when no vertex penetrates; 3 when the outputs are written but some vertices \
                           still penetrate (iteration budget or distortion bound reached); 1 on any other error.";
