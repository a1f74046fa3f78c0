//! Which burn device a run computes on. The backends are cargo features of this crate (`flex`
//! for the CPU, `cuda`, `wgpu`), so a binary can only offer the ones it was built with; asking
//! for another says which feature to build with instead of failing somewhere inside burn.

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

/// A compute device kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ComputeDevice {
    /// burn's `flex` CPU backend (multi-threaded, SIMD).
    Cpu,
    /// The first NVIDIA GPU, through CUDA.
    Cuda,
    /// The default GPU adapter through wgpu (Vulkan, Metal, DX12).
    Wgpu,
}

impl ComputeDevice {
    /// The cargo feature of the `synthgen` package that provides this backend.
    pub fn feature(self) -> &'static str {
        match self {
            ComputeDevice::Cpu => "model",
            ComputeDevice::Cuda => "cuda",
            ComputeDevice::Wgpu => "wgpu",
        }
    }

    fn name(self) -> &'static str {
        match self {
            ComputeDevice::Cpu => "cpu",
            ComputeDevice::Cuda => "cuda",
            ComputeDevice::Wgpu => "wgpu",
        }
    }

    /// The device, or an error naming the feature this build lacks.
    pub fn device(self) -> Result<Device, DeviceError> {
        let missing = Err(DeviceError { kind: self });
        match self {
            #[cfg(feature = "flex")]
            ComputeDevice::Cpu => Ok(Device::flex()),
            #[cfg(feature = "cuda")]
            ComputeDevice::Cuda => Ok(Device::cuda(0)),
            #[cfg(feature = "wgpu")]
            ComputeDevice::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[allow(unreachable_patterns)]
            _ => missing,
        }
    }
}

/// A device this build was compiled without.
#[derive(Debug, thiserror::Error)]
#[error(
    "--device {}: this synthgen was built without the `{}` feature; build it with `cargo build --release -p synthgen --features {}`",
    kind.name(),
    kind.feature(),
    kind.feature()
)]
pub struct DeviceError {
    /// The device asked for (`--device`).
    pub kind: ComputeDevice,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_backend_left_out_of_the_build_names_its_feature() {
        #[cfg(not(feature = "cuda"))]
        {
            let error = ComputeDevice::Cuda.device().unwrap_err().to_string();
            assert!(error.contains("--device cuda") && error.contains("--features cuda"), "{error}");
        }
        #[cfg(feature = "flex")]
        assert!(ComputeDevice::Cpu.device().is_ok());
    }
}
