//! Joint names: `assets inspect` finds the 21 keypoints of rigs named after WebXR, Mixamo,
//! Rigify and MANO as it does MakeHuman's, refuses a rig it cannot map with a joint map to
//! start from, and takes any other naming from `--joint-map`.
//!
//! The rigs are the embedded default hand with its bones renamed (and, for the namings
//! that have them, tip joints added at the fingertip vertices), written without the
//! keypoints synthgen stores, so that every keypoint has to come from the names.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::Vector3;
use serde_json::Value;
use synthgen::assets::{gltf_io, Bone, HandAsset, HandSide, Keypoint, BONE_NAMES};

/// What each naming calls the MakeHuman bones, in [`BONE_NAMES`] order, and its five tip
/// joints (thumb … little) if it has them. Written out here rather than taken from the
/// library, so that a wrong table there fails these tests.
struct Naming<'a> {
    id: &'a str,
    bones: [&'a str; 22],
    tips: Option<[&'a str; 5]>,
}

const WEBXR: Naming<'static> = Naming {
    id: "webxr",
    bones: [
        "elbow",
        "arm-twist",
        "wrist",
        "index-finger-metacarpal",
        "middle-finger-metacarpal",
        "ring-finger-metacarpal",
        "pinky-finger-metacarpal",
        "thumb-metacarpal",
        "thumb-phalanx-proximal",
        "thumb-phalanx-distal",
        "index-finger-phalanx-proximal",
        "index-finger-phalanx-intermediate",
        "index-finger-phalanx-distal",
        "middle-finger-phalanx-proximal",
        "middle-finger-phalanx-intermediate",
        "middle-finger-phalanx-distal",
        "ring-finger-phalanx-proximal",
        "ring-finger-phalanx-intermediate",
        "ring-finger-phalanx-distal",
        "pinky-finger-phalanx-proximal",
        "pinky-finger-phalanx-intermediate",
        "pinky-finger-phalanx-distal",
    ],
    tips: Some(["thumb-tip", "index-finger-tip", "middle-finger-tip", "ring-finger-tip", "pinky-finger-tip"]),
};

/// Mixamo for the right hand; [`spelled`] makes the left hand's names.
const MIXAMO: Naming<'static> = Naming {
    id: "mixamo",
    bones: [
        "mixamorig:RightForeArm",
        "mixamorig:RightForeArmTwist",
        "mixamorig:RightHand",
        "carpal1",
        "carpal2",
        "carpal3",
        "carpal4",
        "mixamorig:RightHandThumb1",
        "mixamorig:RightHandThumb2",
        "mixamorig:RightHandThumb3",
        "mixamorig:RightHandIndex1",
        "mixamorig:RightHandIndex2",
        "mixamorig:RightHandIndex3",
        "mixamorig:RightHandMiddle1",
        "mixamorig:RightHandMiddle2",
        "mixamorig:RightHandMiddle3",
        "mixamorig:RightHandRing1",
        "mixamorig:RightHandRing2",
        "mixamorig:RightHandRing3",
        "mixamorig:RightHandPinky1",
        "mixamorig:RightHandPinky2",
        "mixamorig:RightHandPinky3",
    ],
    tips: Some([
        "mixamorig:RightHandThumb4",
        "mixamorig:RightHandIndex4",
        "mixamorig:RightHandMiddle4",
        "mixamorig:RightHandRing4",
        "mixamorig:RightHandPinky4",
    ]),
};

const RIGIFY: Naming<'static> = Naming {
    id: "rigify",
    bones: [
        "forearm.R",
        "forearm_twist.R",
        "hand.R",
        "palm.01.R",
        "palm.02.R",
        "palm.03.R",
        "palm.04.R",
        "thumb.01.R",
        "thumb.02.R",
        "thumb.03.R",
        "f_index.01.R",
        "f_index.02.R",
        "f_index.03.R",
        "f_middle.01.R",
        "f_middle.02.R",
        "f_middle.03.R",
        "f_ring.01.R",
        "f_ring.02.R",
        "f_ring.03.R",
        "f_pinky.01.R",
        "f_pinky.02.R",
        "f_pinky.03.R",
    ],
    tips: None,
};

const MANO: Naming<'static> = Naming {
    id: "mano",
    bones: [
        "right_elbow",
        "right_elbow_twist",
        "right_wrist",
        "right_carpal1",
        "right_carpal2",
        "right_carpal3",
        "right_carpal4",
        "right_thumb1",
        "right_thumb2",
        "right_thumb3",
        "right_index1",
        "right_index2",
        "right_index3",
        "right_middle1",
        "right_middle2",
        "right_middle3",
        "right_ring1",
        "right_ring2",
        "right_ring3",
        "right_pinky1",
        "right_pinky2",
        "right_pinky3",
    ],
    tips: None,
};

/// A right-hand name as the left hand spells it.
fn spelled(name: &str, side: HandSide) -> String {
    match side {
        HandSide::Right => name.to_string(),
        HandSide::Left => name.replace("Right", "Left").replace("right_", "left_").replace(".R", ".L"),
    }
}

/// The default hand of `side` with its bones renamed by `naming`, and tip joints at the
/// fingertip vertices where the naming has tips.
fn renamed(side: HandSide, naming: &Naming) -> HandAsset {
    let mut hand = HandAsset::default_hand(side).unwrap();
    let rest = gltf_io::rest_keypoints(&hand);
    assert_eq!(hand.skeleton.bones.iter().map(|b| b.name.as_str()).collect::<Vec<_>>(), BONE_NAMES);
    for (bone, name) in hand.skeleton.bones.iter_mut().zip(naming.bones) {
        bone.name = spelled(name, side);
    }
    if let Some(tips) = naming.tips {
        for (finger, tip) in tips.iter().enumerate() {
            let last = hand.skeleton.index_of(&spelled(naming.bones[9 + 3 * finger], side)).unwrap();
            let at = rest[4 + 4 * finger];
            let head = Vector3::new(at[0] as f64, at[1] as f64, at[2] as f64);
            let parent = hand.skeleton.bones[last].clone();
            let tail = head + (head - parent.head).normalize() * 0.005;
            hand.skeleton.bones.push(Bone { name: spelled(tip, side), parent: Some(last), head, tail, frame: parent.frame });
        }
        for target in &mut hand.shape_targets {
            target.head_offsets.resize(hand.skeleton.bones.len(), [0.0; 3]);
        }
    }
    hand
}

/// The hand as a `.glb` that keeps everything but the keypoints synthgen stores.
fn write_without_keypoints(dir: &Path, name: &str, hand: &HandAsset) -> PathBuf {
    let glb = gltf_io::write_glb(hand).unwrap();
    let parts = gltf::binary::Glb::from_slice(&glb).unwrap();
    let mut json: Value = serde_json::from_slice(&parts.json).unwrap();
    let extras = json["meshes"][0]["extras"]["synthgen"].as_object_mut().expect("synthgen extras");
    assert!(extras.remove("keypoints").is_some(), "the written file stores keypoints");
    let json = serde_json::to_vec(&json).unwrap();
    let bytes = gltf::binary::Glb { header: parts.header, json: json.into(), bin: parts.bin }.to_vec().unwrap();
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

fn synthgen(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_synthgen")).args(args).output().expect("run synthgen")
}

/// `assets inspect --json` of a hand file, with `extra` flags.
fn inspect(hand: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["assets", "inspect", "--json", "--hand", hand.to_str().unwrap()];
    args.extend(extra);
    let out = synthgen(&args);
    assert!(out.status.success(), "inspect {} failed:\n{}", hand.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `assets inspect` that must fail: its stderr, after checking it wrote nothing to stdout.
fn inspect_error(hand: &Path, extra: &[&str]) -> String {
    let mut args = vec!["assets", "inspect", "--hand", hand.to_str().unwrap()];
    args.extend(extra);
    let out = synthgen(&args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "inspect {} succeeded:\n{}", hand.display(), String::from_utf8_lossy(&out.stdout));
    assert!(out.stdout.is_empty(), "printed a report before failing: {}", String::from_utf8_lossy(&out.stdout));
    stderr
}

/// Checks that `report` has the default hand's 21 keypoints (within f32 storage), tips as
/// tip-joint heads where `tip_joints`, else the very same tip vertices.
fn assert_keypoints_of_the_default(report: &Value, side: HandSide, tip_joints: bool, what: &str) {
    let original = HandAsset::default_hand(side).unwrap();
    let expected = gltf_io::rest_keypoints(&original);
    let keypoints = report["keypoints"].as_array().unwrap();
    assert_eq!(keypoints.len(), 21, "{what}");
    for (k, kp) in keypoints.iter().enumerate() {
        let name = kp["name"].as_str().unwrap();
        let at: Vec<f64> = kp["rest_m"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let d = (0..3).map(|i| (at[i] - expected[k][i] as f64).powi(2)).sum::<f64>().sqrt();
        assert!(d < 1e-5, "{what}: {name} is {:.3} mm from the MakeHuman original's", d * 1000.0);
        match (synthgen::assets::is_fingertip(k), tip_joints, original.keypoints[k]) {
            (true, true, _) => assert!(kp["source"]["bone_head"].is_u64(), "{what}: {name} should be a tip joint: {kp}"),
            (true, false, Keypoint::Vertex(v)) => assert_eq!(kp["source"]["vertex"], v, "{what}: {name}"),
            (false, _, _) => assert!(kp["source"]["bone_head"].is_u64(), "{what}: {name}: {kp}"),
            (true, false, other) => panic!("the default {name} is {other:?}"),
        }
    }
}

#[test]
fn rigs_named_after_webxr_mixamo_rigify_and_mano_map_all_21_keypoints_where_makehuman_has_them() {
    let dir = tempfile::tempdir().unwrap();
    // The MakeHuman original itself, its keypoints derived from the names as well.
    for side in HandSide::BOTH {
        let path = write_without_keypoints(dir.path(), &format!("{}-makehuman.glb", side.name()), &HandAsset::default_hand(side).unwrap());
        let report = inspect(&path, &[]);
        assert_eq!(report["joint_names"], "makehuman");
        assert_keypoints_of_the_default(&report, side, false, &format!("makehuman {side:?}"));
    }
    for (naming, sides) in
        [(&WEBXR, &[HandSide::Right][..]), (&MIXAMO, &HandSide::BOTH[..]), (&RIGIFY, &HandSide::BOTH[..]), (&MANO, &HandSide::BOTH[..])]
    {
        for &side in sides {
            let what = format!("{} {side:?}", naming.id);
            let path = write_without_keypoints(dir.path(), &format!("{}-{}.glb", side.name(), naming.id), &renamed(side, naming));
            let report = inspect(&path, &[]);
            assert_eq!(report["joint_names"], naming.id, "{what}");
            assert!(report["joint_map_file"].is_null(), "{what}");
            assert_keypoints_of_the_default(&report, side, naming.tips.is_some(), &what);
            // Each keypoint sits on the bone the naming gives it (names as stored: no `.L`/`.R`).
            let stored = |name: &str| spelled(name, side).trim_end_matches(".R").trim_end_matches(".L").to_string();
            assert_eq!(report["keypoints"][1]["bone"], stored(naming.bones[7]), "{what}: thumb_cmc");
            assert_eq!(report["keypoints"][19]["bone"], stored(naming.bones[21]), "{what}: little_dip");
            assert_eq!(report["roles"]["index_mcp"], stored(naming.bones[10]), "{what}");
            if let Some(tips) = naming.tips {
                assert_eq!(report["keypoints"][8]["bone"], stored(tips[1]), "{what}: index_tip");
            }
        }
    }
    // The text report names the scheme too.
    let path = dir.path().join("right-webxr.glb");
    let out = synthgen(&["assets", "inspect", "--hand", path.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("joint names:     webxr (W3C WebXR Hand Input)"), "{text}");
}

#[test]
fn the_extra_bones_that_posing_needs_are_reported_where_a_naming_has_them() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_without_keypoints(dir.path(), "right-rigify.glb", &renamed(HandSide::Right, &RIGIFY));
    let roles = inspect(&path, &[])["roles"].clone();
    assert_eq!(roles["forearm"], "forearm");
    assert_eq!(roles["index_metacarpal"], "palm.01");
    assert_eq!(roles["little_metacarpal"], "palm.04");
    assert!(roles["forearm_twist"].is_null(), "Rigify has no forearm twist bone: {roles}");
    let path = write_without_keypoints(dir.path(), "left-mixamo.glb", &renamed(HandSide::Left, &MIXAMO));
    let roles = inspect(&path, &[])["roles"].clone();
    assert_eq!(roles["forearm"], "mixamorig:LeftForeArm");
    assert!(roles["index_metacarpal"].is_null(), "Mixamo has no metacarpals: {roles}");
}

/// The Rigify rig with three bones renamed to what no naming knows.
fn rigify_with_nonsense(dir: &Path) -> PathBuf {
    let mut hand = renamed(HandSide::Right, &RIGIFY);
    for (from, to) in [("thumb.02.R", "Bone.001"), ("f_index.02.R", "Bone.002"), ("f_ring.03.R", "Bone.003")] {
        hand.skeleton.bones.iter_mut().find(|b| b.name == from).unwrap().name = to.into();
    }
    write_without_keypoints(dir, "right-mixed.glb", &hand)
}

#[test]
fn a_rig_no_naming_maps_is_refused_with_the_missing_keypoints_and_a_joint_map_to_start_from() {
    let dir = tempfile::tempdir().unwrap();
    let path = rigify_with_nonsense(dir.path());
    let err = inspect_error(&path, &[]);
    assert!(err.contains(&path.display().to_string()) && err.contains("do not map to the 21 keypoints"), "{err}");
    assert!(err.contains("has a bone for thumb_mcp, index_pip, ring_dip, ring_tip."), "the keypoints no naming maps: {err}");
    assert!(err.contains("Closest: rigify, which maps 17 of 21"), "{err}");
    assert!(err.contains("thumb_mcp (thumb.02.R)") && err.contains("ring_tip (f_ring.03.R, for the tip vertex)"), "{err}");
    // The snippet: the closest naming's matches, the rest commented, the file's bones listed.
    let snippet = &err[err.find("# Joint map for right-mixed.glb").expect("a joint map in the message")..];
    for line in
        ["wrist = \"hand\"", "thumb_cmc = \"thumb.01\"", "# thumb_mcp = \"\"  # rigify: thumb.02.R", "# index_pip = \"\"", "forearm = \"forearm\""]
    {
        assert!(snippet.lines().any(|l| l.starts_with(line)), "no line `{line}` in\n{snippet}");
    }
    assert!(snippet.contains("Bone.001, ") && snippet.contains("Bone.003"), "the file's bones are listed: {snippet}");

    // Filled in, the snippet is a joint map that gives the original keypoints.
    let filled = snippet
        .replace("# thumb_mcp = \"\"", "thumb_mcp = \"Bone.001\"")
        .replace("# index_pip = \"\"", "index_pip = \"Bone.002\"")
        .replace("# ring_dip = \"\"", "ring_dip = \"Bone.003\"");
    let map = dir.path().join("mixed.toml");
    std::fs::write(&map, filled).unwrap();
    let report = inspect(&path, &["--joint-map", map.to_str().unwrap()]);
    assert_eq!(report["joint_names"], "joint-map");
    assert_eq!(report["joint_map_file"], map.to_str().unwrap());
    assert_keypoints_of_the_default(&report, HandSide::Right, false, "filled-in snippet");
}

#[test]
fn a_joint_map_names_the_bones_of_a_rig_no_naming_knows() {
    let dir = tempfile::tempdir().unwrap();
    // Every bone renamed to a number, and tip joints that only the map names.
    let names: Vec<String> = (0..27).map(|i| format!("Joint_{i:02}")).collect();
    let naming =
        Naming { id: "numbered", bones: std::array::from_fn(|i| names[i].as_str()), tips: Some(std::array::from_fn(|i| names[22 + i].as_str())) };
    let path = write_without_keypoints(dir.path(), "right-custom.glb", &renamed(HandSide::Right, &naming));
    let err = inspect_error(&path, &[]);
    assert!(err.contains("right-custom.glb") && err.contains("do not map to the 21 keypoints"), "{err}");

    // keypoint role → MakeHuman bone index (or tip joint index), written as the map says.
    let roles: [(&str, usize); 21] = [
        ("wrist", 2),
        ("thumb_cmc", 7),
        ("thumb_mcp", 8),
        ("thumb_ip", 9),
        ("thumb_tip", 22),
        ("index_mcp", 10),
        ("index_pip", 11),
        ("index_dip", 12),
        ("index_tip", 23),
        ("middle_mcp", 13),
        ("middle_pip", 14),
        ("middle_dip", 15),
        ("middle_tip", 24),
        ("ring_mcp", 16),
        ("ring_pip", 17),
        ("ring_dip", 18),
        ("ring_tip", 25),
        ("little_mcp", 19),
        ("little_pip", 20),
        ("little_dip", 21),
        ("little_tip", 26),
    ];
    // Written in left-hand spellings (a suffix, a prefix): the map ignores sides and case.
    let spelling = |i: usize| match i % 2 {
        0 => format!("joint_{i:02}.L"),
        _ => format!("Left_JOINT_{i:02}"),
    };
    let map_text: String = roles.iter().map(|(role, i)| format!("{role} = \"{}\"\n", spelling(*i))).collect::<String>() + "forearm = \"Joint_00\"\n";
    let map = dir.path().join("custom.toml");
    std::fs::write(&map, &map_text).unwrap();
    let report = inspect(&path, &["--joint-map", map.to_str().unwrap()]);
    assert_eq!(report["joint_names"], "joint-map");
    assert_eq!(report["roles"]["forearm"], "Joint_00");
    assert_keypoints_of_the_default(&report, HandSide::Right, true, "custom joint map");

    // Without the tip lines, the tips are the fingertip vertices again.
    let no_tips: String = map_text.lines().filter(|l| !l.contains("_tip")).map(|l| format!("{l}\n")).collect();
    std::fs::write(&map, no_tips).unwrap();
    assert_keypoints_of_the_default(&inspect(&path, &["--joint-map", map.to_str().unwrap()]), HandSide::Right, false, "map without tips");
}

#[test]
fn a_joint_map_naming_bones_the_file_lacks_is_refused_naming_the_map_and_the_bones() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_without_keypoints(dir.path(), "right-rigify.glb", &renamed(HandSide::Right, &RIGIFY));
    let mut text: String = [
        ("wrist", "hand"),
        ("thumb_cmc", "thumb.01"),
        ("thumb_mcp", "thumb.02"),
        ("thumb_ip", "thumb.03"),
        ("index_mcp", "f_index.01"),
        ("index_pip", "f_index.2"),
        ("index_dip", "f_index.03"),
        ("middle_mcp", "f_middle.01"),
        ("middle_pip", "f_middle.02"),
        ("middle_dip", "f_middle.03"),
        ("ring_mcp", "f_ring.01"),
        ("ring_pip", "f_ring.02"),
        ("ring_dip", "f_ring.03"),
        ("little_mcp", "f_pinky.01"),
        ("little_pip", "f_pinky.02"),
        ("little_dip", "f_pinky.03"),
    ]
    .iter()
    .map(|(role, bone)| format!("{role} = \"{bone}\"\n"))
    .collect();
    text += "index_tip = \"f_index.tip\"\n";
    let map = dir.path().join("wrong.toml");
    std::fs::write(&map, &text).unwrap();
    let err = inspect_error(&path, &["--joint-map", map.to_str().unwrap()]);
    assert!(err.contains(&format!("joint map {}", map.display())) && err.contains("right-rigify.glb"), "{err}");
    assert!(err.contains("\"f_index.2\" (index_pip; did you mean \"f_index.02\"?)"), "{err}");
    assert!(err.contains("\"f_index.tip\" (index_tip"), "{err}");
    assert!(!err.contains("\"f_index.03\" ("), "only the missing bones are named: {err}");

    // The same map, corrected, is accepted.
    std::fs::write(&map, text.replace("f_index.2\"", "f_index.02\"").replace("index_tip = \"f_index.tip\"\n", "")).unwrap();
    assert_keypoints_of_the_default(&inspect(&path, &["--joint-map", map.to_str().unwrap()]), HandSide::Right, false, "corrected map");

    // A map that is not one is refused before the hand is read.
    std::fs::write(&map, "wrist = \"hand\"\nthumb_base = \"thumb.01\"\n").unwrap();
    let err = inspect_error(Path::new("no-such-hand.glb"), &["--joint-map", map.to_str().unwrap()]);
    assert!(err.contains("wrong.toml") && err.contains("unknown role `thumb_base`") && !err.contains("no-such-hand"), "{err}");
}
