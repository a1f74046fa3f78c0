//! `synthgen refine`: remove self- and hand–hand penetration from OBJ meshes.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{ensure, Result};
use clap::{Args, ValueEnum};

use handmesh::arap::ArapWeights;
use handmesh::{refine, weld_by_position, RefineConfig, TriMesh};
use synthgen::assets::obj_io::{read_obj, write_mesh};

/// Refine meshes at inference: push penetrating vertices out of the surface
/// they are inside (the mesh itself, or any other input mesh) while an
/// as-rigid-as-possible term keeps each mesh's shape, then print the
/// penetration depth and intersection volume before and after.
///
/// Meshes are read as OBJ in metres; vertices that share a position (UV
/// seams) are welded while refining, and each refined mesh is written with
/// its input's vertices in the input's order and its input's triangles
/// (positions and triangles only), so vertex i stays the template's vertex i.
/// A mesh open at the forearm cut is closed by a cap over each boundary loop
/// for the inside tests.
#[derive(Debug, Args)]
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
    let config = RefineConfig {
        max_iterations: args.max_iterations,
        weights: match args.weights {
            Weights::Cotangent => ArapWeights::Cotangent,
            Weights::Uniform => ArapWeights::Uniform,
        },
        self_collisions: !args.no_self,
        ..RefineConfig::default()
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
        write!(out, "before:\n{}after:\n{}", report.before, report.after)?;
        writeln!(
            out,
            "{} iterations, {}",
            report.iterations,
            if report.converged { "no vertex penetrates" } else { "iteration budget reached, some vertices still penetrate" }
        )?;
    }
    Ok(())
}
