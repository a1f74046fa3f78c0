//! `README.md`, the dataset card: the dataset described for the Hugging Face `datasets`
//! library and Hub, the schema of its samples and its splits in the card's YAML front
//! matter, so that `datasets.load_dataset(DIR)` loads any dataset as it is.
//!
//! Without a card, `datasets`' webdataset loader infers the schema from the first five
//! samples of the first shard. Those five are one sequence, and what is drawn per sequence
//! may be absent there (no sleeve, a map instead of a sky): the field becomes a column of
//! nulls and the first later sample that has it fails to cast ("Couldn't cast array of type
//! string to null"). The card states every column instead. The `json` column's schema is
//! derived from the label types themselves (an exemplar with every optional field set,
//! read back in field order), so it cannot drift from what the generator writes.

use std::fs;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use serde_json::{json, Value};

use crate::codec::{HANDS, JOINTS_PER_HAND};
use crate::error::{Error, ErrorKind};
use crate::index::{listing_path, ShardIndex, SPLITS_DIR};
use crate::labels::{CameraLabels, Environment, FrameLabels, Ground, HandLabels, JointAngles, SceneParams, Shirt, Skin, Sky, Sleeve};
use crate::manifest::DatasetManifest;
use crate::{fsutil, Member};

/// The dataset card at the dataset root.
pub const CARD_FILE: &str = "README.md";

/// A column type of the `datasets` library, as its YAML writes it.
#[derive(Clone, Debug, PartialEq)]
enum Feature {
    /// A scalar: `int64`, `float32`, `float64`, `bool`, `string`, `binary`.
    Value(&'static str),
    /// An encoded image, decoded to a PIL image on access.
    Image,
    /// A list of any length of one type.
    List(Box<Feature>),
    /// Named fields, in order.
    Struct(Vec<(String, Feature)>),
}

impl Feature {
    /// The feature's body as `datasets` writes it beside a field's `name`: `dtype: float64`,
    /// `list: …` or `struct: [fields]`.
    fn body(&self) -> (&'static str, Value) {
        match self {
            Feature::Value(dtype) => ("dtype", json!(dtype)),
            Feature::Image => ("dtype", json!("image")),
            Feature::Struct(fields) => ("struct", fields_yaml(fields)),
            // A list of scalars names the scalar, a list of structs lists the fields.
            Feature::List(item) => match item.body() {
                ("dtype", dtype) => ("list", dtype),
                ("struct", fields) => ("list", fields),
                (key, body) => ("list", json!({ key: body })),
            },
        }
    }
}

/// `[{name, dtype | list | struct}, …]`, the YAML form of named fields.
fn fields_yaml(fields: &[(String, Feature)]) -> Value {
    let entries = fields.iter().map(|(name, feature)| {
        let (key, body) = feature.body();
        json!({ "name": name, key: body })
    });
    Value::Array(entries.collect())
}

/// Reads the feature a JSON value has: the element type of an array (all elements alike),
/// the fields of an object in their order. A null or an empty array has no type and is an
/// error, which is why the exemplar sets every optional field.
impl<'de> Deserialize<'de> for Feature {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(FeatureVisitor)
    }
}

struct FeatureVisitor;

impl<'de> Visitor<'de> for FeatureVisitor {
    type Value = Feature;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value with a type (not null, not an empty array)")
    }
    fn visit_bool<E>(self, _: bool) -> Result<Feature, E> {
        Ok(Feature::Value("bool"))
    }
    fn visit_u64<E>(self, _: u64) -> Result<Feature, E> {
        Ok(Feature::Value("int64"))
    }
    fn visit_i64<E>(self, _: i64) -> Result<Feature, E> {
        Ok(Feature::Value("int64"))
    }
    fn visit_f64<E>(self, _: f64) -> Result<Feature, E> {
        Ok(Feature::Value("float64"))
    }
    fn visit_str<E>(self, _: &str) -> Result<Feature, E> {
        Ok(Feature::Value("string"))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Feature, E> {
        Err(E::custom("null has no type"))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Feature, A::Error> {
        let first: Feature = seq.next_element()?.ok_or_else(|| de::Error::custom("an empty array has no element type"))?;
        while let Some(next) = seq.next_element::<Feature>()? {
            if next != first {
                return Err(de::Error::custom(format!("array of mixed types: {first:?} and {next:?}")));
            }
        }
        Ok(Feature::List(Box::new(first)))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Feature, A::Error> {
        let mut fields = Vec::new();
        while let Some((name, feature)) = map.next_entry::<String, Feature>()? {
            fields.push((name, feature));
        }
        Ok(Feature::Struct(fields))
    }
}

/// A frame's labels with every optional field set and every list non-empty: what the
/// schema of the `json` column is read from.
fn exemplar() -> FrameLabels {
    let camera = CameraLabels {
        fov_max_deg: Some(180.0),
        keypoints_2d: [[Some([0.5, 0.5]); JOINTS_PER_HAND]; HANDS],
        verts_visible: [vec![true], vec![true]],
        bbox: [Some([0.0, 0.0, 1.0, 1.0]); HANDS],
        ..CameraLabels::default()
    };
    let hand = HandLabels {
        rotations: vec![[1.0, 0.0, 0.0, 0.0]],
        joint_angles: vec![JointAngles::default()],
        shape_target_weights: vec![0.0],
        ..HandLabels::default()
    };
    let sky = Sky { ground: Ground { albedo: [0.2; 3], ..Ground::default() }, ..Sky::default() };
    let scene = SceneParams {
        environment: Environment { hdri: Some("map".to_owned()), sky: Some(sky), ..Environment::default() },
        sleeve: Some(Sleeve { cuff_from_wrist_m: 0.05, colour: [0.5; 3], roughness: 0.7 }),
        shirt: Some(Shirt { colour: [0.5; 3], roughness: 0.7 }),
        plate: Some("plate".to_owned()),
        skin: Skin { texture: Some("skin".to_owned()), ..Skin::default() },
        ..SceneParams::default()
    };
    FrameLabels { cameras: vec![camera], hands: [hand.clone(), hand], scene, ..FrameLabels::default() }
}

/// The schema of the `json` member.
fn labels_feature() -> Feature {
    let text = serde_json::to_string(&exemplar()).expect("labels serialise");
    serde_json::from_str(&text).expect("the exemplar sets every field (tested)")
}

/// The column of one member: images and masks decode to images, depth stays EXR bytes,
/// point arrays are nested lists.
fn member_feature(member: &Member) -> Feature {
    let list = |item| Feature::List(Box::new(item));
    match member {
        Member::Rgb { .. } | Member::Mask { .. } => Feature::Image,
        Member::Depth { .. } => Feature::Value("binary"),
        Member::Verts | Member::Joints => list(list(list(Feature::Value("float32")))),
        Member::Labels => labels_feature(),
    }
}

/// Every column of a sample of a dataset with these members: the key and the shard
/// `datasets` adds, then the members by name.
fn sample_features(members: &[Member]) -> Vec<(String, Feature)> {
    let key_columns = ["__key__", "__url__"].map(|name| (name.to_owned(), Feature::Value("string")));
    key_columns.into_iter().chain(members.iter().map(|m| (m.name(), member_feature(m)))).collect()
}

/// The splits the card names: each `splits/*.json` with its shards (relative to the root),
/// sorted by name, or else `train` holding every indexed shard.
fn card_splits(root: &Path, index: &ShardIndex) -> Result<Vec<(String, Vec<String>)>, Error> {
    let mut names = Vec::new();
    match fs::read_dir(root.join(SPLITS_DIR)) {
        Ok(entries) => {
            for entry in entries {
                let path = entry.map_err(|e| Error::from(ErrorKind::Io(e)).in_file(&root.join(SPLITS_DIR)))?.path();
                if let (Some(stem), Some("json")) = (path.file_stem().and_then(|s| s.to_str()), path.extension().and_then(|e| e.to_str())) {
                    names.push(stem.to_owned());
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::from(ErrorKind::Io(e)).in_file(&root.join(SPLITS_DIR))),
    }
    names.sort();
    if names.is_empty() {
        return Ok(vec![("train".to_owned(), index.shardlist.iter().map(|entry| entry.url.clone()).collect())]);
    }
    names
        .into_iter()
        .map(|name| {
            let split = ShardIndex::read(&listing_path(root, Some(&name)))?;
            let urls = split.shardlist.into_iter().map(|entry| entry.url.strip_prefix("../").unwrap_or(&entry.url).to_owned()).collect();
            Ok((name, urls))
        })
        .collect()
}

/// The card's text: YAML front matter (`configs` with the splits' files, `dataset_info`
/// with the columns), then what the dataset is and how to load it.
fn card_text(manifest: &DatasetManifest, index: &ShardIndex, splits: &[(String, Vec<String>)]) -> String {
    let data_files: Vec<Value> = splits.iter().map(|(name, paths)| json!({ "split": name, "path": paths })).collect();
    let configs = json!([{ "config_name": "default", "data_files": data_files }]);
    let info = json!({ "features": fields_yaml(&sample_features(&manifest.members)) });
    // JSON is YAML: the front matter holds each value as indented JSON.
    let yaml = |value: &Value| serde_json::to_string_pretty(value).expect("JSON values serialise").replace('\n', "\n  ");
    let generator = &manifest.generator;
    let revision = generator.git_revision.as_deref().map(|r| format!(" (revision {r})")).unwrap_or_default();
    let rig = manifest.rig.get("name").and_then(Value::as_str).unwrap_or("unnamed");
    let cameras = manifest.members.iter().filter_map(Member::camera).max().map_or(0, |c| c + 1);
    let pixels = match manifest.renderer {
        Some(_) => "rendered with Blender's Cycles",
        None => "labels only, no images",
    };
    let split_list = splits.iter().map(|(name, paths)| format!("{name} ({} shards)", paths.len())).collect::<Vec<_>>().join(", ");
    let counts = &manifest.counts;
    let planned = match index.shardlist.len() == counts.sequences as usize {
        true => String::new(),
        false => format!(" of the {} planned", counts.frames),
    };
    format!(
        "---\nconfigs:\n  {}\ndataset_info:\n  {}\n---\n\n# Two hands seen from the `{rig}` rig\n\n\
         Synthetic egocentric frames of two hands with forearms, {pixels}: {} frames{planned} in {} sequences \
         ({} cameras, {} vertices per hand). Made by {} {}{revision} from seed {}; `dataset.json` holds \
         the whole configuration. Format: synthgen's dataset specification, version {}.\n\n\
         Splits: {split_list}.\n\n## Loading\n\n```python\nimport datasets\n\
         dataset = datasets.load_dataset(\"path/to/this/directory\")\n```\n\n\
         or, with `webdataset` or `wids`, `shardindex.json` and `splits/*.json`.\n",
        yaml(&configs),
        yaml(&info),
        index.total_samples(),
        index.shardlist.len(),
        cameras,
        manifest.templates.vertices_per_hand,
        generator.name,
        generator.version,
        manifest.seed,
        manifest.spec_version,
    )
}

/// Writes `root/README.md` (atomically) for the dataset's manifest, index and splits as
/// they are on disk. Returns its path.
pub fn write_card(root: &Path) -> Result<PathBuf, Error> {
    let manifest = DatasetManifest::read(root)?;
    let index = ShardIndex::read(&listing_path(root, None))?;
    let splits = card_splits(root, &index)?;
    let path = root.join(CARD_FILE);
    fsutil::write_atomic(&path, card_text(&manifest, &index, &splits).as_bytes())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_labels_schema_follows_the_types_in_field_order() {
        let Feature::Struct(fields) = labels_feature() else { panic!("the labels are an object") };
        let names: Vec<&str> = fields.iter().map(|(name, _)| name.as_str()).collect();
        assert_eq!(names, ["sequence", "frame", "head", "cameras", "hands", "collision_push_m", "scene"]);
        let find = |fields: &[(String, Feature)], name: &str| fields.iter().find(|(n, _)| n == name).map(|(_, f)| f.clone()).unwrap();
        assert_eq!(find(&fields, "sequence"), Feature::Value("int64"));
        let Feature::Struct(scene) = find(&fields, "scene") else { panic!("scene is an object") };
        let Feature::Struct(environment) = find(&scene, "environment") else { panic!("environment is an object") };
        // The optional fields a first shard may lack have their types.
        assert_eq!(find(&environment, "hdri"), Feature::Value("string"));
        assert!(matches!(find(&environment, "sky"), Feature::Struct(_)));
        assert!(matches!(find(&scene, "sleeve"), Feature::Struct(_)));
        assert_eq!(find(&scene, "plate"), Feature::Value("string"));
        let Feature::List(camera) = find(&fields, "cameras") else { panic!("cameras are a list") };
        let Feature::Struct(camera) = *camera else { panic!("a camera is an object") };
        assert_eq!(find(&camera, "fov_max_deg"), Feature::Value("float64"));
        let point = Feature::List(Box::new(Feature::Value("float64")));
        assert_eq!(find(&camera, "keypoints_2d"), Feature::List(Box::new(Feature::List(Box::new(point)))));
    }

    #[test]
    fn null_and_empty_arrays_have_no_type() {
        for text in ["null", "[]", "{\"a\": [1, \"b\"]}"] {
            assert!(serde_json::from_str::<Feature>(text).is_err(), "{text}");
        }
    }

    #[test]
    fn features_are_written_as_datasets_writes_them() {
        let members = [Member::Rgb { camera: 0, format: crate::RgbFormat::Png }, Member::Depth { camera: 0 }, Member::Verts];
        let yaml = fields_yaml(&sample_features(&members));
        let expected = json!([
            { "name": "__key__", "dtype": "string" },
            { "name": "__url__", "dtype": "string" },
            { "name": "cam0.png", "dtype": "image" },
            { "name": "cam0.depth.exr", "dtype": "binary" },
            { "name": "verts.npy", "list": { "list": { "list": "float32" } } },
        ]);
        assert_eq!(yaml, expected);
        let Value::Array(labels) = fields_yaml(&[("json".to_owned(), labels_feature())]) else { unreachable!() };
        let joint_angles = &labels[0]["struct"][4]["list"][1];
        assert_eq!(joint_angles["name"], "joint_angles");
        assert_eq!(joint_angles["list"][0], json!({ "name": "flexion", "dtype": "float64" }));
    }
}
