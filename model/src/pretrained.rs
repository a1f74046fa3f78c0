//! torchvision's ImageNet weights into a ResNet backbone, from a `.pth` (PyTorch pickle) or
//! `.safetensors` file the user provides, through burn-store.
//!
//! The backbone already has torchvision's names ([`crate::backbone`]); two renames remain:
//! a block's shortcut `downsample.0`/`downsample.1` is `downsample.conv`/`downsample.bn` here,
//! and batch norm's `weight`/`bias` are burn's `gamma`/`beta` (burn-store's PyTorch adapter).
//! The classifier (`fc.*`) and the `num_batches_tracked` counters have no place in the trunk
//! and are ignored; any other key left over, any backbone parameter the file lacks and any
//! shape mismatch is an error that names them, so a ResNet-18 file given to a ResNet-50 (or a
//! file of another network) fails instead of loading half.

use std::path::{Path, PathBuf};

use burn::store::{ApplyResult, ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};

use crate::backbone::{ResNet, ResNetDepth};

/// torchvision's ImageNet weights of a ResNet, as its `models/resnet.py` publishes them
/// (`IMAGENET1K_V1`). The file name carries the first eight hex digits of the file's SHA-256,
/// which is what torch's `check_hash` verifies.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TorchvisionWeights {
    /// The file's name under [`TORCHVISION_BASE_URL`], e.g. `resnet50-0676ba61.pth`.
    pub file_name: &'static str,
}

/// Where torchvision's weights are published.
pub const TORCHVISION_BASE_URL: &str = "https://download.pytorch.org/models/";

impl TorchvisionWeights {
    /// The weights of the ResNet of `depth`.
    pub fn of(depth: ResNetDepth) -> Self {
        let file_name = match depth {
            ResNetDepth::ResNet18 => "resnet18-f37072fd.pth",
            ResNetDepth::ResNet34 => "resnet34-b627a593.pth",
            ResNetDepth::ResNet50 => "resnet50-0676ba61.pth",
        };
        Self { file_name }
    }

    /// The SHA-256 prefix from the file name (`resnet50-0676ba61.pth` → `0676ba61`).
    pub fn sha256_prefix(&self) -> &'static str {
        let stem = self.file_name.trim_end_matches(".pth");
        stem.rsplit('-').next().unwrap_or(stem)
    }

    /// The download URL under `base` (torchvision's, or a mirror's).
    pub fn url(&self, base: &str) -> String {
        format!("{}/{}", base.trim_end_matches('/'), self.file_name)
    }

    /// Where `synthgen model fetch-weights` keeps them: `<cache>/weights/<file name>`.
    pub fn cached_path(&self, cache: &Path) -> PathBuf {
        cache.join("weights").join(self.file_name)
    }
}

/// Why a weight file cannot be loaded into the backbone.
#[derive(Debug, thiserror::Error)]
pub enum PretrainedError {
    /// A file whose extension is not `.pth`, `.pt` or `.safetensors`.
    #[error("{path}: expected a torchvision checkpoint ending in .pth, .pt or .safetensors")]
    Format {
        /// The file.
        path: PathBuf,
    },
    /// A file that does not open or decode as a checkpoint of its format.
    #[error("{path}: cannot read the weights")]
    Read {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: crate::Cause,
    },
    /// A checkpoint whose keys or shapes do not match the backbone (another depth, or
    /// another network).
    #[error("{path}: does not match the backbone ({count} problems): {}", .problems.join("; "))]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// Problems found in all.
        count: usize,
        /// The first eight of them: backbone parameters the file lacks, file keys with no place
        /// in the backbone, shape mismatches.
        problems: Vec<String>,
    },
}

/// Renames from torchvision's keys to the backbone's, in order: the shortcut's layers, then
/// every batch norm into its [`crate::norm::Norm::Batch`] variant.
const REMAP: [(&str, &str); 3] = [
    (r"\.downsample\.0\.", ".downsample.conv."),
    (r"\.downsample\.1\.", ".downsample.bn."),
    (r"(bn\d?)\.(weight|bias|running_mean|running_var)$", "${1}.Batch.${2}"),
];

/// Problems listed in an error at most (a wrong network mismatches everywhere).
const LISTED: usize = 8;

/// Loads `path` into `backbone`; returns how many tensors were applied.
pub fn load_torchvision(backbone: &mut ResNet, path: &Path) -> Result<usize, PretrainedError> {
    let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let result = match extension {
        "pth" | "pt" => {
            let store = REMAP.iter().fold(PytorchStore::from_file(path), |s, (from, to)| s.with_key_remapping(*from, *to));
            backbone
                .load_from(&mut store.allow_partial(true).validate(false))
                .map_err(|e| PretrainedError::Read { path: path.into(), source: e.into() })?
        }
        "safetensors" => {
            let store = REMAP.iter().fold(SafetensorsStore::from_file(path), |s, (from, to)| s.with_key_remapping(*from, *to));
            let mut store = store.with_from_adapter(PyTorchToBurnAdapter).allow_partial(true).validate(false);
            backbone.load_from(&mut store).map_err(|e| PretrainedError::Read { path: path.into(), source: e.into() })?
        }
        _ => return Err(PretrainedError::Format { path: path.into() }),
    };
    check(&result).map_err(|problems| PretrainedError::Mismatch {
        path: path.into(),
        count: problems.len(),
        problems: problems.into_iter().take(LISTED).collect(),
    })?;
    Ok(result.applied.len())
}

fn check(result: &ApplyResult) -> Result<(), Vec<String>> {
    let ignored = |key: &str| key.starts_with("fc.") || key.ends_with("num_batches_tracked");
    let mut problems: Vec<String> = result.errors.iter().map(|e| e.to_string()).collect();
    problems.extend(result.missing.iter().map(|(key, _)| format!("backbone parameter {key} is not in the file")));
    problems.extend(result.unused.iter().filter(|k| !ignored(k)).map(|key| format!("file key {key} has no place in the backbone")));
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

#[cfg(test)]
mod tests {
    use burn::prelude::*;
    use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, SafetensorsStore};

    use super::*;
    use crate::backbone::ResNetDepth;

    /// A ResNet-18 written under torchvision's names, as `torch.save(resnet18().state_dict())`
    /// converted to safetensors would hold them.
    fn torchvision_file(net: &ResNet, path: &Path) {
        let mut store = SafetensorsStore::from_file(path)
            .with_to_adapter(BurnToPyTorchAdapter)
            .with_key_remapping(r"\.Batch\.", ".")
            .with_key_remapping(r"\.downsample\.conv\.", ".downsample.0.")
            .with_key_remapping(r"\.downsample\.bn\.", ".downsample.1.");
        net.save_into(&mut store).unwrap();
    }

    /// The tensor names in a safetensors file's JSON header.
    fn keys(path: &Path) -> Vec<String> {
        let bytes = std::fs::read(path).unwrap();
        let len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&bytes[8..8 + len]).unwrap();
        header.keys().filter(|k| *k != "__metadata__").cloned().collect()
    }

    #[test]
    fn torchvision_names_load_exactly_and_a_wrong_network_is_refused_by_key() {
        let device = Device::default();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("resnet18.safetensors");
        let source = ResNet::new(ResNetDepth::ResNet18, crate::norm::NormKind::Batch, false, &device);
        torchvision_file(&source, &path);
        let names = keys(&path);
        for key in
            ["conv1.weight", "bn1.weight", "bn1.running_var", "layer1.1.conv2.weight", "layer2.0.downsample.0.weight", "layer4.0.downsample.1.bias"]
        {
            assert!(names.iter().any(|k| k == key), "{key} not in {names:?}");
        }
        assert!(!names.iter().any(|k| k.contains("gamma") || k.contains("downsample.conv")), "{names:?}");

        let mut target = ResNet::new(ResNetDepth::ResNet18, crate::norm::NormKind::Batch, false, &device);
        let applied = load_torchvision(&mut target, &path).unwrap();
        assert_eq!(applied, names.len());
        let x = Tensor::<4>::random([1, 3, 64, 64], burn::tensor::Distribution::Default, &device);
        let (a, b) = (source.forward(x.clone()).into_data(), target.forward(x).into_data());
        assert_eq!(a.try_to_vec::<f32>().unwrap(), b.try_to_vec::<f32>().unwrap());

        let mut wrong = ResNet::new(ResNetDepth::ResNet50, crate::norm::NormKind::Batch, false, &device);
        let err = load_torchvision(&mut wrong, &path).unwrap_err().to_string();
        assert!(err.contains("resnet18.safetensors") && err.contains("does not match the backbone"), "{err}");
        assert!(err.contains("layer1.0.conv3.weight") || err.contains("Shape mismatch"), "{err}");

        let err = load_torchvision(&mut target, &dir.path().join("weights.bin")).unwrap_err().to_string();
        assert!(err.contains("weights.bin") && err.contains(".safetensors"), "{err}");
    }
}
