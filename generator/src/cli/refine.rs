//! `synthgen refine`: remove self- and hand–hand penetration from OBJ meshes.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context, Result};
use clap::{Args, ValueEnum};

use handmesh::arap::ArapWeights;
use handmesh::{refine, weld_by_position, RefineConfig, TriMesh};
use synthgen::assets::obj_io::write_mesh;

/// Refine meshes at inference: push penetrating vertices out of the surface
/// they are inside (the mesh itself, or any other input mesh) while an
/// as-rigid-as-possible term keeps each mesh's shape, then print the
/// penetration depth and intersection volume before and after.
///
/// Meshes are read as OBJ in metres; vertices that share a position (UV
/// seams) are welded, and the refined mesh is written welded, positions and
/// triangles only. A mesh open at the forearm cut is closed by a cap over
/// each boundary loop for the inside tests.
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
    let mut meshes =
        args.inputs.iter().map(|p| read_obj(p, args.weld_tolerance)).collect::<Result<Vec<_>>>()?;
    let report = refine(&mut meshes, &config).map_err(|e| {
        let path = args.inputs[e.mesh()].display().to_string();
        anyhow::Error::new(e).context(format!("refining {path}"))
    })?;
    for (mesh, path) in meshes.iter().zip(&args.outputs) {
        write_mesh(path, mesh, "refined by synthgen refine")?;
    }

    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        for (i, path) in args.inputs.iter().enumerate() {
            writeln!(out, "mesh {i}: {} ({} vertices)", path.display(), meshes[i].positions.len())?;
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

/// All triangles of all objects in an OBJ file, welded by position.
fn read_obj(path: &Path, tolerance: f32) -> Result<TriMesh> {
    let options = tobj::LoadOptions { triangulate: true, single_index: true, ..Default::default() };
    let (models, _materials) = tobj::load_obj(path, &options).with_context(|| format!("reading OBJ {}", path.display()))?;
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for model in &models {
        let base = positions.len() as u32;
        positions.extend(model.mesh.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        triangles.extend(model.mesh.indices.chunks_exact(3).map(|t| [t[0] + base, t[1] + base, t[2] + base]));
    }
    if triangles.is_empty() {
        bail!("OBJ {} has no faces", path.display());
    }
    Ok(weld_by_position(&positions, &triangles, tolerance).0)
}
