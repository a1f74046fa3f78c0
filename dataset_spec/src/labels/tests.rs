//! The record reads back as written, writes the bytes it always wrote, and has exactly the
//! fields SPEC.md lists, in the order it writes them.

use std::collections::BTreeMap;
use std::fmt;

use serde::de::{DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};

use super::*;

/// A record with every optional part present, so that every object of the schema is in it.
fn example() -> FrameLabels {
    let pose = [[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, -0.25], [0.0, 0.0, 1.0, 0.5], [0.0, 0.0, 0.0, 1.0]];
    let camera = CameraLabels {
        name: "front-left".into(),
        width: 640,
        height: 480,
        k: [[300.0, 0.0, 320.5], [0.0, 301.5, 240.5], [0.0, 0.0, 1.0]],
        distortion: "fisheye_equidistant".into(),
        fov_max_deg: Some(150.0),
        t_cam_world: pose,
        keypoints_2d: [[Some([10.5, 20.25]); JOINTS_PER_HAND], [None; JOINTS_PER_HAND]],
        keypoints_visible: [[true; JOINTS_PER_HAND], [false; JOINTS_PER_HAND]],
        verts_visible: [vec![true, false, true], vec![false]],
        bbox: [Some([1.5, 2.5, 30.0, 40.0]), None],
    };
    let hand = HandLabels {
        rotations: vec![[1.0, 0.0, -0.0, 0.0], [0.5, 0.5, 0.5, -0.5]],
        joint_angles: vec![JointAngles { flexion: 10.0, abduction: -5.5, twist: 0.25 }; 2],
        root: pose,
        shape: [0.1, -0.2, 0.3, -0.4, 1.0],
        shape_target_weights: vec![0.1, 0.0, 0.3],
        key_poses: KeyPoseBlend { from: 3, to: 7, weight: 0.125 },
        key_pose_names: ["fist".into(), "flat".into()],
    };
    FrameLabels {
        sequence: 12,
        frame: 34,
        head: pose,
        cameras: vec![camera.clone(), camera],
        hands: [hand.clone(), hand],
        collision_push_m: 0.004,
        scene: SceneParams {
            environment: Environment {
                hdri: Some("city".into()),
                sky: Some(Sky {
                    sun_elevation_deg: 30.0,
                    altitude_m: 500.0,
                    air: 1.0,
                    dust: 2.5,
                    ozone: 0.75,
                    ground: Ground { depth_m: 1.5, albedo: [0.2, 0.18, 0.15] },
                }),
                rotation_deg: 85.5,
                strength: 0.75,
            },
            white_balance: WhiteBalance { temperature_k: 5950.0, tint: -0.01 },
            skin: Skin {
                melanin: 0.5,
                haemoglobin: 0.25,
                roughness: 0.4,
                subsurface_scale: 1.5,
                pattern_offset_m: [9.0, 0.5, 3.75],
                texture: Some("skins/freckled".into()),
            },
            sleeve: Some(Sleeve { cuff_from_wrist_m: 0.05, colour: [0.5, 0.25, 0.75], roughness: 0.6 }),
            shirt: Some(Shirt { colour: [0.5, 0.25, 0.75], roughness: 0.6 }),
            plate: Some("plates/desk".into()),
            sensor: Sensor { exposure_ev: -0.5, shot_noise: 0.001, read_noise: 0.000_004 },
        },
    }
}

#[test]
fn a_record_of_spec_version_4_reads_without_a_skin_texture() {
    let mut json = serde_json::to_value(example()).unwrap();
    json["scene"]["skin"].as_object_mut().unwrap().remove("texture").unwrap();
    assert_eq!(serde_json::from_value::<FrameLabels>(json).unwrap().scene.skin.texture, None);
}

#[test]
fn a_record_of_spec_version_7_reads_without_a_shirt() {
    let mut json = serde_json::to_value(example()).unwrap();
    json["scene"].as_object_mut().unwrap().remove("shirt").unwrap();
    assert_eq!(serde_json::from_value::<FrameLabels>(json).unwrap().scene.shirt, None);
}

#[test]
fn a_record_reads_back_as_written() {
    let record = example();
    let json = serde_json::to_vec(&record).unwrap();
    assert_eq!(serde_json::from_slice::<FrameLabels>(&json).unwrap(), record);
    let blank = FrameLabels::default();
    assert_eq!(serde_json::from_slice::<FrameLabels>(&serde_json::to_vec(&blank).unwrap()).unwrap(), blank);
}

/// The exact bytes of a hand: field names and order, and numbers as serde_json writes an
/// `f64` (`1.0`, `-0.0`) and an `f32` (`0.1`, not `0.10000000149011612`).
#[test]
fn a_hand_is_written_as_it_always_was() {
    let expected = concat!(
        r#"{"rotations":[[1.0,0.0,-0.0,0.0],[0.5,0.5,0.5,-0.5]],"#,
        r#""joint_angles":[{"flexion":10.0,"abduction":-5.5,"twist":0.25},{"flexion":10.0,"abduction":-5.5,"twist":0.25}],"#,
        r#""root":[[0.0,-1.0,0.0,0.1],[1.0,0.0,0.0,-0.25],[0.0,0.0,1.0,0.5],[0.0,0.0,0.0,1.0]],"#,
        r#""shape":[0.1,-0.2,0.3,-0.4,1.0],"shape_target_weights":[0.1,0.0,0.3],"#,
        r#""key_poses":{"from":3,"to":7,"weight":0.125},"key_pose_names":["fist","flat"]}"#,
    );
    assert_eq!(serde_json::to_string(&example().hands[0]).unwrap(), expected);
}

#[test]
fn vertex_flags_are_strings_of_zeros_and_ones() {
    let camera = &example().cameras[0];
    let value = serde_json::to_value(camera).unwrap();
    assert_eq!(value["verts_visible"], serde_json::json!(["101", "0"]));
    let mut bad = value;
    bad["verts_visible"][1] = "02".into();
    let error = serde_json::from_value::<CameraLabels>(bad).unwrap_err().to_string();
    assert!(error.contains("visibility flag '2'"), "{error}");
}

/// `text`'s spans in backticks.
fn backticked(text: &str) -> impl Iterator<Item = &str> {
    text.split('`').skip(1).step_by(2)
}

/// Joins an object's path and one of its keys (the root's path is empty).
fn child(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

/// The fields SPEC.md documents in its `json` section, by object path (keys from the root
/// joined with `.`, arrays left out: `cameras` is each camera). The section's conventions:
/// every `| field | content |` table lists one object's fields in the order written, the
/// first table the root's and each later one the object named first in backticks in the
/// line before it; a backticked `{a, b}` in a row lists the fields of that row's object.
fn documented_fields() -> BTreeMap<String, Vec<String>> {
    const SPEC: &str = include_str!("../../SPEC.md");
    let start = SPEC.find("### The `json` member").expect("SPEC.md has a section on the json member");
    let section = &SPEC[start..];
    let section = &section[..section.find("\n## ").unwrap_or(section.len())];
    let mut fields: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let (mut lead_in, mut tables, mut table) = ("", 0, None::<String>);
    for line in section.lines() {
        if !line.starts_with('|') {
            table = None;
            if !line.trim().is_empty() {
                lead_in = line;
            }
            continue;
        }
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let [field, content] = cells[..] else { panic!("SPEC.md: a row of other than two cells: {line}") };
        if [field, content] == ["field", "content"] {
            let path = match tables {
                0 => String::new(),
                _ => backticked(lead_in).next().unwrap_or_else(|| panic!("SPEC.md: {lead_in:?} names no object for the table after it")).to_owned(),
            };
            tables += 1;
            table = Some(path);
            continue;
        }
        let Some(path) = &table else { continue };
        if field.starts_with("---") {
            continue;
        }
        let names: Vec<&str> = backticked(field).collect();
        fields.entry(path.clone()).or_default().extend(names.iter().map(|n| n.to_string()));
        let mut nested = backticked(content).filter_map(|span| span.strip_prefix('{')?.strip_suffix('}'));
        if let Some(list) = nested.next() {
            let [name] = names[..] else { panic!("SPEC.md: the fields {list:?} belong to one of several: {line}") };
            assert!(nested.next().is_none(), "SPEC.md: two field lists in one row: {line}");
            fields.insert(child(path, name), list.split(", ").map(str::to_owned).collect());
        }
    }
    fields
}

/// Collects the fields of every object of a JSON document, in the order written, by the
/// paths of [`documented_fields`] (the elements of an array must have the same fields).
struct WrittenFields<'a> {
    path: String,
    found: &'a mut BTreeMap<String, Vec<String>>,
}

impl<'de> DeserializeSeed<'de> for WrittenFields<'_> {
    type Value = ();

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<(), D::Error> {
        deserializer.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for WrittenFields<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any JSON value")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let WrittenFields { path, found } = self;
        let mut keys = Vec::new();
        while let Some(key) = map.next_key::<String>()? {
            map.next_value_seed(WrittenFields { path: child(&path, &key), found: &mut *found })?;
            keys.push(key);
        }
        if let Some(other) = found.insert(path.clone(), keys.clone()) {
            assert_eq!(other, keys, "two objects at `{path}` with different fields");
        }
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element_seed(WrittenFields { path: self.path.clone(), found: &mut *self.found })?.is_some() {}
        Ok(())
    }

    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }

    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }

    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }

    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }

    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }

    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }
}

/// SPEC.md and the types cannot drift apart: a field added, renamed, removed or moved on
/// either side fails here, nested objects included.
#[test]
fn spec_md_lists_exactly_the_fields_written_in_their_order() {
    let json = serde_json::to_string(&example()).unwrap();
    let mut written = BTreeMap::new();
    WrittenFields { path: String::new(), found: &mut written }.deserialize(&mut serde_json::Deserializer::from_str(&json)).unwrap();
    assert_eq!(documented_fields(), written, "SPEC.md's `json` tables (left) and the fields FrameLabels writes (right)");
}
