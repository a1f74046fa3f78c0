//! Which burn device a run computes on. The backends are cargo features of this crate (`flex`
//! for the CPU, `tch` for libtorch's CPU kernels, `cuda`, `wgpu`), so a binary can only offer
//! the ones it was built with; asking for another says which feature to build with instead of
//! failing somewhere inside burn.

use burn::prelude::Device;
use serde::{Deserialize, Serialize};

/// A compute device kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ComputeDevice {
    /// burn's `flex` CPU backend (multi-threaded, SIMD).
    Cpu,
    /// libtorch's CPU kernels (oneDNN convolutions, MKL) through burn-tch: PyTorch's own speed
    /// on the CPU, for a build linked against an installed PyTorch.
    Torch,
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
            ComputeDevice::Torch => "tch",
            ComputeDevice::Cuda => "cuda",
            ComputeDevice::Wgpu => "wgpu",
        }
    }

    fn name(self) -> &'static str {
        match self {
            ComputeDevice::Cpu => "cpu",
            ComputeDevice::Torch => "torch",
            ComputeDevice::Cuda => "cuda",
            ComputeDevice::Wgpu => "wgpu",
        }
    }

    /// The command that builds a synthgen offering this device.
    fn build_command(self) -> String {
        match self {
            // It needs PyTorch installed first, which the script does.
            ComputeDevice::Torch => {
                "`scripts/libtorch.sh` (it installs PyTorch 2.9.0 and runs `cargo build --release -p synthgen --features tch`; the binary is target/tch/release/synthgen)".to_owned()
            }
            _ => format!("`cargo build --release -p synthgen --features {}`", self.feature()),
        }
    }

    /// The device, or an error naming the feature this build lacks.
    pub fn device(self) -> Result<Device, DeviceError> {
        let missing = Err(DeviceError { kind: self });
        match self {
            #[cfg(feature = "flex")]
            ComputeDevice::Cpu => Ok(Device::flex()),
            // Deprecated upstream in favour of the CubeCL backends, none of which matches
            // libtorch on the CPU yet (model/README.md has the measurements).
            #[cfg(feature = "tch")]
            #[allow(deprecated)]
            ComputeDevice::Torch => Ok(Device::libtorch()),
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
#[error("--device {}: this synthgen was built without the `{}` feature; build it with {}", kind.name(), kind.feature(), kind.build_command())]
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
        #[cfg(not(feature = "tch"))]
        {
            let error = ComputeDevice::Torch.device().unwrap_err().to_string();
            assert!(error.contains("--device torch") && error.contains("scripts/libtorch.sh") && error.contains("--features tch"), "{error}");
        }
        #[cfg(feature = "flex")]
        assert!(ComputeDevice::Cpu.device().is_ok());
    }
}
