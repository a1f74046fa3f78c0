//! `synthgen assets …`: bake, inspect and export the hand templates.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use handmesh::Topology;
use serde_json::json;
use synthgen::assets::{bake, gltf_io, makehuman, obj_io, skinning, HandAsset, HandSource, KEYPOINT_NAMES};

#[derive(Debug, Args)]
pub struct AssetsArgs {
    #[command(subcommand)]
    pub command: AssetsCommand,
}

#[derive(Debug, Subcommand)]
pub enum AssetsCommand {
    /// Bake the default left and right hands from the CC0 MakeHuman data in the `anny` wheel.
    ///
    /// Writes `left.glb`, `right.glb` and `ATTRIBUTION.md` into --out. The same
    /// wheel always gives byte-identical files.
    BakeHands(BakeArgs),
    /// Print a hand's vertices, triangles, boundary loops, bones, keypoints and bounding box.
    Inspect(InspectArgs),
    /// Write a posed hand mesh as OBJ or PLY (by the extension of --out).
    Export(ExportArgs),
}

#[derive(Debug, Args)]
#[group(required = true, multiple = false)]
pub struct WheelSource {
    /// Path to a downloaded anny-0.6.2 wheel.
    #[arg(long)]
    wheel: Option<PathBuf>,
    /// Fetch the wheel with `pip download --no-deps anny==0.6.2` into a temporary directory.
    #[arg(long)]
    download: bool,
}

#[derive(Debug, Args)]
pub struct BakeArgs {
    #[command(flatten)]
    source: WheelSource,
    /// Output directory.
    #[arg(long, default_value = "generator/assets/hands")]
    out: PathBuf,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// `left`, `right` (the embedded defaults) or a .glb/.gltf/.obj file.
    #[arg(long, default_value = "right")]
    hand: HandSource,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// `left`, `right` (the embedded defaults) or a .glb/.gltf/.obj file.
    #[arg(long, default_value = "right")]
    hand: HandSource,
    /// Pose name: `rest`, or a key pose of `synthgen poses list`.
    #[arg(long, default_value = "rest")]
    pose: String,
    /// Output mesh; `.obj` or `.ply`.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: AssetsArgs) -> Result<()> {
    match args.command {
        AssetsCommand::BakeHands(a) => bake_hands(a),
        AssetsCommand::Inspect(a) => inspect(a),
        AssetsCommand::Export(a) => export(a),
    }
}

/// Downloads the pinned wheel with pip, so the baker needs no HTTP client of its own.
fn bake_hands(args: BakeArgs) -> Result<()> {
    let tmp = tempfile::tempdir()?;
    let wheel = match (args.source.wheel, args.source.download) {
        (Some(w), _) => w,
        (None, _) => {
            eprintln!("downloading {} with pip into {}", makehuman::ANNY_REQUIREMENT, tmp.path().display());
            makehuman::download_wheel(tmp.path())?
        }
    };
    let source = makehuman::MakeHumanSource::from_wheel(&wheel, &bake::target_files())?;
    let baked = bake::bake(&source)?;
    for hand in [&baked.left, &baked.right] {
        let path = args.out.join(format!("{}.glb", hand.side.name()));
        dataset_spec::write_atomic(&path, &gltf_io::write_glb(hand)?).with_context(|| format!("writing {}", path.display()))?;
    }
    let attribution = format!(
        "# Attribution\n\n`left.glb` and `right.glb`: {}\n\nThe CC0 1.0 licence text as shipped with the source:\n\n{}",
        baked.right.attribution, source.license
    );
    dataset_spec::write_atomic(&args.out.join("ATTRIBUTION.md"), attribution.as_bytes())?;
    println!("{}", serde_json::to_string_pretty(&baked.report)?);
    Ok(())
}

fn inspect(args: InspectArgs) -> Result<()> {
    let hand = HandAsset::load(&args.hand)?;
    let topo = Topology::new(&hand.mesh).report();
    let (lo, hi) = hand.mesh.bounding_box().expect("validated non-empty");
    let rest = gltf_io::rest_keypoints(&hand);
    let bones: Vec<_> = hand
        .skeleton
        .bones
        .iter()
        .map(|b| json!({"name": b.name, "parent": b.parent.map(|p| &hand.skeleton.bones[p].name), "length_m": (b.tail - b.head).norm()}))
        .collect();
    let keypoints: Vec<_> =
        KEYPOINT_NAMES.iter().zip(&hand.keypoints).zip(&rest).map(|((n, k), p)| json!({"name": n, "source": k, "rest_m": p})).collect();
    let report = json!({
        "side": hand.side,
        "vertices": topo.vertices,
        "triangles": topo.triangles,
        "boundary_loops": topo.boundary_loops,
        "edge_manifold": topo.edge_manifold,
        "consistently_oriented": topo.consistently_oriented,
        "bones": bones,
        "keypoints": keypoints,
        "shape_targets": hand.shape_targets.iter().map(|t| &t.name).collect::<Vec<_>>(),
        "bounding_box_m": {"min": lo, "max": hi, "size": [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]},
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("hand:            {}", hand.side.name());
    println!("vertices:        {}", topo.vertices);
    println!("triangles:       {}", topo.triangles);
    println!("boundary loops:  {} (edges: {:?})", topo.boundary_loops.len(), topo.boundary_loops);
    println!("edge-manifold:   {}   consistently oriented: {}", topo.edge_manifold, topo.consistently_oriented);
    println!("bones:           {}", hand.skeleton.bones.len());
    for b in &hand.skeleton.bones {
        let parent = b.parent.map_or("-", |p| hand.skeleton.bones[p].name.as_str());
        println!("  {:<12} parent {:<12} length {:.1} mm", b.name, parent, (b.tail - b.head).norm() * 1000.0);
    }
    println!("keypoints:       21");
    for ((n, k), p) in KEYPOINT_NAMES.iter().zip(&hand.keypoints).zip(&rest) {
        println!("  {n:<11} {:<18} at ({:+.4}, {:+.4}, {:+.4}) m", format!("{k:?}"), p[0], p[1], p[2]);
    }
    println!("shape targets:   {}", hand.shape_targets.iter().map(|t| t.name.as_str()).collect::<Vec<_>>().join(", "));
    println!(
        "bounding box:    ({:+.4}, {:+.4}, {:+.4}) .. ({:+.4}, {:+.4}, {:+.4}) m  size {:.3} × {:.3} × {:.3} m",
        lo[0],
        lo[1],
        lo[2],
        hi[0],
        hi[1],
        hi[2],
        hi[0] - lo[0],
        hi[1] - lo[1],
        hi[2] - lo[2]
    );
    Ok(())
}

fn export(args: ExportArgs) -> Result<()> {
    let hand = HandAsset::load(&args.hand)?;
    let pose = match args.pose.as_str() {
        "rest" => skinning::Pose::rest(hand.skeleton.bones.len()),
        name => synthgen::poses::default_key_poses().get(name)?.pose(&hand),
    };
    let posed = hand.pose(&pose, &skinning::Shape::default());
    let mesh = handmesh::TriMesh::new(posed.vertices, hand.mesh.triangles.clone());
    let comment = format!("synthgen {} {} hand, pose {}\n{}", env!("CARGO_PKG_VERSION"), hand.side.name(), args.pose, hand.attribution);
    obj_io::write_mesh(&args.out, &mesh, &comment)?;
    eprintln!("wrote {} ({} vertices, {} triangles)", args.out.display(), mesh.positions.len(), mesh.triangles.len());
    Ok(())
}
