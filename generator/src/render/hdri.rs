//! The environment maps that light the scenes and form their backgrounds, and the optional
//! images beside them: background plates shown behind the hands instead, skin textures.
//!
//! The default set is `hdri/manifest.toml` (embedded): the eight CC0 maps that Blender
//! ships, looked up in the Blender that renders. User directories add every `.hdr`/`.exr`
//! they hold under the id `DIRNAME/STEM`. Ids are what the scene sampler draws and the
//! labels record, so the label stage needs only [`HdriLibrary::ids`]; paths are resolved
//! once Blender is known ([`HdriLibrary::resolve`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Deserialize;

use super::BlenderInfo;

const MANIFEST: &str = include_str!("../../hdri/manifest.toml");

/// Where a map's file is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HdriSource {
    /// A file in Blender's `datafiles/studiolights/world`.
    Blender {
        /// The file's name there, from the manifest, e.g. `city.exr`.
        file: String,
    },
    /// A file the user named (through a directory).
    File(PathBuf),
}

/// One environment map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HdriEntry {
    /// What the scene sampler draws and the labels record: the manifest's id for Blender's
    /// maps, `DIRNAME/STEM` for a user's file.
    pub id: String,
    /// Where its file is.
    pub source: HdriSource,
}

/// Why the environment maps cannot be listed or found.
#[derive(Debug, thiserror::Error)]
pub enum HdriError {
    /// The embedded manifest does not parse: a fault of the synthgen build, not of the input.
    #[error("the embedded hdri/manifest.toml is invalid")]
    Manifest(#[from] toml::de::Error),
    /// A manifest entry has a `source` other than `blender`.
    #[error("hdri/manifest.toml: source {kind:?} of `{id}` is unknown; expected \"blender\"")]
    Source {
        /// The entry's id.
        id: String,
        /// The `source` value found.
        kind: String,
    },
    /// A directory given with `--hdri-dir`, `--plate-dir` or `--skin-texture-dir` cannot be
    /// resolved or listed.
    #[error("cannot list image directory {}", dir.display())]
    ReadDir {
        /// The directory as given.
        dir: PathBuf,
        /// The file system's error.
        #[source]
        source: std::io::Error,
    },
    /// A directory holds no file with any of the accepted extensions.
    #[error("directory {} holds no {} file", dir.display(), extensions.join(" or ."))]
    EmptyDir {
        /// The directory as given.
        dir: PathBuf,
        /// The accepted extensions, without the dot and matched in any case, e.g. `hdr`, `exr`.
        extensions: &'static [&'static str],
    },
    /// Two maps, plates or textures get the same id, e.g. files of the same stem in
    /// directories of the same name.
    #[error("image id `{id}` is given twice ({first} and {second}); rename one of the files or directories")]
    DuplicateId {
        /// The id they share.
        id: String,
        /// The first with it: `Blender's FILE` for a default map, else the file's path.
        first: String,
        /// The second, in the same form.
        second: String,
    },
    /// There are no maps at all: the defaults are turned off and no directory was given.
    #[error("no environment maps: --no-default-hdris needs at least one --hdri-dir")]
    None,
    /// A map's file is not there when the paths are resolved for the Blender that renders.
    #[error("environment map `{id}`: {} does not exist{hint}", path.display())]
    Missing {
        /// The map's id, as in the labels.
        id: String,
        /// Where the file was expected.
        path: PathBuf,
        /// Appended to the message: a hint for Blender's own maps, empty for a user's file.
        hint: &'static str,
    },
    /// A map, plate or texture does not decode in full; Blender would render it as its magenta
    /// "missing texture" without an error.
    #[error("{what} `{id}`: {} does not decode as an image; replace or remove the file", path.display())]
    Undecodable {
        /// What the file is: `environment map`, `background plate` or `skin texture`.
        what: &'static str,
        /// Its id, as in the labels.
        id: String,
        /// The file that failed to decode.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: Box<image::ImageError>,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    hdri: Vec<ManifestEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestEntry {
    id: String,
    source: String,
    file: String,
}

/// The environment maps of a run, in draw order: the defaults, then each directory's files
/// sorted by name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HdriLibrary {
    entries: Vec<HdriEntry>,
}

impl HdriLibrary {
    /// The manifest's maps (when `defaults`) and those of `dirs`.
    pub fn new(defaults: bool, dirs: &[PathBuf]) -> Result<HdriLibrary, HdriError> {
        let mut entries = Vec::new();
        if defaults {
            let manifest: Manifest = toml::from_str(MANIFEST)?;
            for e in manifest.hdri {
                if e.source != "blender" {
                    return Err(HdriError::Source { id: e.id, kind: e.source });
                }
                entries.push(HdriEntry { id: e.id, source: HdriSource::Blender { file: e.file } });
            }
        }
        for dir in dirs {
            entries.extend(directory_entries(dir, HDRI_EXTENSIONS)?);
        }
        if entries.is_empty() {
            return Err(HdriError::None);
        }
        unique_ids(&entries)?;
        Ok(HdriLibrary { entries })
    }

    /// The ids, in draw order: what [`crate::scene::SceneConfig::hdris`] takes.
    pub fn ids(&self) -> Vec<String> {
        self.entries.iter().map(|e| e.id.clone()).collect()
    }

    /// The file of every map, checked to exist and to decode, with Blender's maps found in
    /// `blender`.
    pub fn resolve(&self, blender: &BlenderInfo) -> Result<BTreeMap<String, PathBuf>, HdriError> {
        let world = blender.datafiles.join("studiolights").join("world");
        let files = self
            .entries
            .iter()
            .map(|e| {
                let (path, hint) = match &e.source {
                    HdriSource::Blender { file } => (world.join(file), " (it should ship with Blender; is this Blender complete?)"),
                    HdriSource::File(path) => (path.clone(), ""),
                };
                if !path.is_file() {
                    return Err(HdriError::Missing { id: e.id.clone(), path, hint });
                }
                Ok((e.id.clone(), path))
            })
            .collect::<Result<_, _>>()?;
        check_decode("environment map", &files)?;
        Ok(files)
    }
}

/// Background plates: every `.png`/`.jpg`/`.jpeg` of `dirs`, by id `DIRNAME/STEM`, checked
/// to decode.
pub fn plates(dirs: &[PathBuf]) -> Result<BTreeMap<String, PathBuf>, HdriError> {
    images("background plate", dirs)
}

/// Skin albedo maps in the templates' UV layout, found as [`plates`] are.
pub fn skin_textures(dirs: &[PathBuf]) -> Result<BTreeMap<String, PathBuf>, HdriError> {
    images("skin texture", dirs)
}

/// Every `.png`/`.jpg`/`.jpeg` of `dirs`, by id `DIRNAME/STEM`, checked to decode; `what` names
/// them in errors.
fn images(what: &'static str, dirs: &[PathBuf]) -> Result<BTreeMap<String, PathBuf>, HdriError> {
    let mut entries = Vec::new();
    for dir in dirs {
        entries.extend(directory_entries(dir, PLATE_EXTENSIONS)?);
    }
    unique_ids(&entries)?;
    let files = entries
        .into_iter()
        .filter_map(|e| match e.source {
            HdriSource::File(path) => Some((e.id, path)),
            HdriSource::Blender { .. } => None,
        })
        .collect();
    check_decode(what, &files)?;
    Ok(files)
}

/// Decodes every file in full (in parallel) and names the first, by id, that does not: Blender
/// renders an image it cannot read as its magenta "missing texture" and carries on, so a
/// damaged file would otherwise reach the shards unnoticed.
fn check_decode(what: &'static str, files: &BTreeMap<String, PathBuf>) -> Result<(), HdriError> {
    let results: Vec<_> = files.par_iter().map(|(id, path)| image::open(path).map(drop).map_err(|source| (id, path, source))).collect();
    match results.into_iter().find_map(Result::err) {
        Some((id, path, source)) => Err(HdriError::Undecodable { what, id: id.clone(), path: path.clone(), source: Box::new(source) }),
        None => Ok(()),
    }
}

const HDRI_EXTENSIONS: &[&str] = &["hdr", "exr"];
const PLATE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];

fn unique_ids(entries: &[HdriEntry]) -> Result<(), HdriError> {
    let mut seen: BTreeMap<&str, &HdriEntry> = BTreeMap::new();
    for e in entries {
        if let Some(first) = seen.insert(&e.id, e) {
            return Err(HdriError::DuplicateId { id: e.id.clone(), first: describe(first), second: describe(e) });
        }
    }
    Ok(())
}

fn describe(e: &HdriEntry) -> String {
    match &e.source {
        HdriSource::Blender { file } => format!("Blender's {file}"),
        HdriSource::File(path) => path.display().to_string(),
    }
}

/// The files of `dir` with one of `extensions`, sorted by name, as `DIRNAME/STEM`.
fn directory_entries(dir: &Path, extensions: &'static [&'static str]) -> Result<Vec<HdriEntry>, HdriError> {
    let read_dir = |source| HdriError::ReadDir { dir: dir.to_path_buf(), source };
    let prefix = dir.canonicalize().map_err(read_dir)?.file_name().map_or_else(|| "hdri".to_owned(), |n| n.to_string_lossy().into_owned());
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read_dir)? {
        let path = entry.map_err(read_dir)?.path();
        let wanted = path.extension().is_some_and(|e| extensions.iter().any(|x| e.eq_ignore_ascii_case(x)));
        if wanted && path.is_file() {
            files.push(path);
        }
    }
    if files.is_empty() {
        return Err(HdriError::EmptyDir { dir: dir.to_path_buf(), extensions });
    }
    files.sort();
    Ok(files
        .into_iter()
        .map(|path| {
            let stem = path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            HdriEntry { id: format!("{prefix}/{stem}"), source: HdriSource::File(path) }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_blenders_eight_maps() {
        let library = HdriLibrary::new(true, &[]).unwrap();
        assert_eq!(library.ids(), ["city", "courtyard", "forest", "interior", "night", "studio", "sunrise", "sunset"]);
    }

    #[test]
    fn directories_add_their_maps_sorted_and_bad_ones_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let maps = dir.path().join("mine");
        std::fs::create_dir(&maps).unwrap();
        for name in ["b.exr", "a.HDR", "notes.txt"] {
            std::fs::write(maps.join(name), b"").unwrap();
        }
        let library = HdriLibrary::new(false, std::slice::from_ref(&maps)).unwrap();
        assert_eq!(library.ids(), ["mine/a", "mine/b"]);

        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        let error = HdriLibrary::new(true, &[empty.clone()]).unwrap_err().to_string();
        assert!(error.contains(&empty.display().to_string()) && error.contains("no hdr or .exr file"), "{error}");
        let error = HdriLibrary::new(true, &[maps.clone(), maps]).unwrap_err().to_string();
        assert!(error.contains("`mine/a` is given twice"), "{error}");
        assert!(matches!(HdriLibrary::new(false, &[]), Err(HdriError::None)));
        image::RgbImage::new(4, 3).save_with_format(empty.join("wall.JPG"), image::ImageFormat::Jpeg).unwrap();
        assert_eq!(plates(&[empty]).unwrap().keys().collect::<Vec<_>>(), ["empty/wall"]);
    }

    /// A map or plate that does not decode stops the run before any frame, naming its file.
    #[test]
    fn a_damaged_file_is_refused_by_its_path() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.hdr");
        let pixels = vec![image::Rgb([0.5f32, 1.0, 2.0]); 8 * 4];
        image::codecs::hdr::HdrEncoder::new(std::fs::File::create(&good).unwrap()).encode(&pixels, 8, 4).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let damaged = dir.path().join("damaged.hdr");
        std::fs::write(&damaged, &bytes[..bytes.len() / 2]).unwrap();
        let files = |paths: &[&Path]| paths.iter().map(|p| (p.file_stem().unwrap().to_string_lossy().into_owned(), p.to_path_buf())).collect();
        check_decode("environment map", &files(&[&good])).unwrap();
        let error = check_decode("environment map", &files(&[&good, &damaged])).unwrap_err().to_string();
        assert!(error.contains("environment map `damaged`") && error.contains(&damaged.display().to_string()), "{error}");

        let plates_dir = dir.path().join("plates");
        std::fs::create_dir(&plates_dir).unwrap();
        std::fs::write(plates_dir.join("wall.png"), b"not a png").unwrap();
        let error = plates(&[plates_dir]).unwrap_err().to_string();
        assert!(error.contains("background plate `plates/wall`") && error.contains("does not decode"), "{error}");
    }
}
