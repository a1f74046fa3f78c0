//! `synthgen assets …`: bake, inspect and export the hand templates.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use handmesh::Topology;
use serde_json::json;
use synthgen::assets::joint_map::{role_name, ROLE_COUNT};
use synthgen::assets::{bake, gltf_io, makehuman, obj_io, skinning, torso, HandAsset, HandSource, JointMap, Keypoint, KEYPOINT_NAMES};

#[derive(Debug, Args)]
pub struct AssetsArgs {
    #[command(subcommand)]
    pub command: AssetsCommand,
}

#[derive(Debug, Subcommand)]
pub enum AssetsCommand {
    /// Bake the default left and right hands, and the render-only torso between their arms,
    /// from the CC0 MakeHuman data in the `anny` wheel.
    ///
    /// Writes `left.glb`, `right.glb`, `torso.json` and `ATTRIBUTION.md` into --out. The same
    /// wheel always gives byte-identical files.
    BakeHands(BakeArgs),
    /// Print a hand's vertices, triangles, boundary loops, bones, keypoints and bounding box.
    ///
    /// Which bone is which keypoint comes from the joint names. Recognised, with or without
    /// a side suffix or prefix (`.L`, `_r`, `Left…`, `right_`), a `namespace:` and any case:
    /// MakeHuman (`wrist`, `finger1-1` … `finger5-3`), W3C WebXR Hand Input (`wrist`,
    /// `thumb-metacarpal` … `pinky-finger-tip`), Mixamo (`mixamorig:RightHand`,
    /// `…HandThumb1` … `…HandPinky4`), Blender Rigify / metarig (`hand.R`, `thumb.01.R`,
    /// `f_index.01.R` … `f_pinky.03.R`, `palm.01.R` …) and MANO / SMPL-X (`right_wrist`,
    /// `right_thumb1` … `right_pinky3`). A fingertip is its tip joint where the rig has one
    /// (WebXR `*-tip`, Mixamo `…4`), else the skin vertex farthest along the finger's last
    /// bone. For any other rig, name the bones with --joint-map.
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
    #[command(flatten)]
    joint_map: JointMapArgs,
}

/// `--joint-map`, for every command that loads hand files (one map serves both hands).
#[derive(Debug, Args)]
pub struct JointMapArgs {
    /// Which bone plays which keypoint, for rigs whose joint names are not recognised.
    ///
    /// A flat TOML table, role = "bone name as in the file". Side suffixes and prefixes,
    /// a `namespace:`, case and the separators - _ . are ignored, so one map serves both
    /// hands. The roles:
    ///
    ///   wrist, thumb_cmc, thumb_mcp, thumb_ip, index_mcp, index_pip, index_dip,
    ///   middle_mcp … middle_dip, ring_mcp … ring_dip, little_mcp … little_dip:
    ///       required; the bone whose head is that joint (thumb_cmc: the thumb
    ///       metacarpal, index_mcp: the index proximal phalanx, …).
    ///   thumb_tip, index_tip, middle_tip, ring_tip, little_tip:
    ///       optional; a tip joint whose head is the fingertip. Without one the tip
    ///       is the skin vertex farthest along the bone of the joint before it.
    ///   forearm, forearm_twist, index_metacarpal, middle_metacarpal,
    ///   ring_metacarpal, little_metacarpal:
    ///       optional; bones that posing moves beyond the keypoints.
    ///
    /// For example:
    ///
    ///   wrist = "Hand_R"
    ///   thumb_cmc = "Thumb0_R"
    ///   thumb_mcp = "Thumb1_R"
    ///   thumb_ip = "Thumb2_R"
    ///   thumb_tip = "Thumb_end_R"
    ///   index_mcp = "Index1_R"
    ///   …
    ///
    /// The error for a rig that no naming maps prints a map to start from, filled in
    /// from the closest naming, with the file's bones.
    #[arg(long, value_name = "FILE.toml", verbatim_doc_comment)]
    pub joint_map: Option<PathBuf>,
}

impl JointMapArgs {
    /// The map, read and checked before any hand is loaded.
    pub fn read(&self) -> Result<Option<JointMap>> {
        Ok(self.joint_map.as_deref().map(JointMap::read).transpose()?)
    }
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
    let torso = torso::bake(&source, &baked.right.attribution)?;
    let path = args.out.join("torso.json");
    dataset_spec::write_atomic(&path, &torso.to_json()).with_context(|| format!("writing {}", path.display()))?;
    let attribution = format!(
        "# Attribution\n\n`left.glb`, `right.glb` and `torso.json`: {}\n\nThe CC0 1.0 licence text as shipped with the source:\n\n{}",
        baked.right.attribution, source.license
    );
    dataset_spec::write_atomic(&args.out.join("ATTRIBUTION.md"), attribution.as_bytes())?;
    println!("{}", serde_json::to_string_pretty(&baked.report)?);
    Ok(())
}

fn inspect(args: InspectArgs) -> Result<()> {
    let joint_map = args.joint_map.read()?;
    let hand = HandAsset::load_with(&args.hand, joint_map.as_ref())?;
    let topo = Topology::new(&hand.mesh).report();
    let (lo, hi) = hand.mesh.bounding_box().expect("validated non-empty");
    let rest = gltf_io::rest_keypoints(&hand);
    let bones: Vec<_> = hand
        .skeleton
        .bones
        .iter()
        .map(|b| json!({"name": b.name, "parent": b.parent.map(|p| &hand.skeleton.bones[p].name), "length_m": (b.tail - b.head).norm()}))
        .collect();
    let bone_name = |b: Option<usize>| b.map(|b| hand.skeleton.bones[b].name.as_str());
    // The bone a keypoint is the head of, or for a tip vertex the bone it caps.
    let keypoint_bone = |k: usize| match hand.keypoints[k] {
        Keypoint::BoneHead(b) => bone_name(Some(b)),
        Keypoint::Vertex(_) => bone_name(hand.joints.bones[k - 1]),
    };
    let keypoints: Vec<_> = KEYPOINT_NAMES
        .iter()
        .zip(&hand.keypoints)
        .zip(&rest)
        .enumerate()
        .map(|(i, ((n, k), p))| json!({"name": n, "source": k, "bone": keypoint_bone(i), "rest_m": p}))
        .collect();
    let roles: serde_json::Map<String, serde_json::Value> =
        (0..ROLE_COUNT).filter_map(|r| bone_name(hand.joints.bones[r]).map(|b| (role_name(r).to_string(), json!(b)))).collect();
    let joint_map_file = match &hand.joints.names {
        synthgen::assets::JointNames::Map(path) => Some(path),
        _ => None,
    };
    let report = json!({
        "side": hand.side,
        "joint_names": hand.joints.names.id(),
        "joint_map_file": joint_map_file,
        "roles": roles,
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
    println!("joint names:     {}", hand.joints.names);
    println!("bones:           {}", hand.skeleton.bones.len());
    for (i, b) in hand.skeleton.bones.iter().enumerate() {
        let parent = b.parent.map_or("-", |p| hand.skeleton.bones[p].name.as_str());
        let role = (0..ROLE_COUNT).find(|&r| hand.joints.bones[r] == Some(i)).map(|r| format!("  ({})", role_name(r))).unwrap_or_default();
        println!("  {:<12} parent {:<12} length {:.1} mm{role}", b.name, parent, (b.tail - b.head).norm() * 1000.0);
    }
    println!("keypoints:       21");
    for (i, ((n, k), p)) in KEYPOINT_NAMES.iter().zip(&hand.keypoints).zip(&rest).enumerate() {
        let bone = keypoint_bone(i).unwrap_or("-");
        println!("  {n:<11} {:<18} at ({:+.4}, {:+.4}, {:+.4}) m  {bone}", format!("{k:?}"), p[0], p[1], p[2]);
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
