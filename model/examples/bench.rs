//! Training throughput of a small configuration on synthetic templates (two mirrored
//! 144-vertex tubes), ResNet-18, 2 views of 64×64, batch 2:
//! `cargo run -p synthgen-model --example bench`.

use std::time::Instant;

use burn::prelude::*;
use synthgen_model::backbone::ResNetDepth;
use synthgen_model::fusion::FusionConfig;
use synthgen_model::label_models::{LabelModels, MeanMesh};
use synthgen_model::loss::{Batch, Cameras};
use synthgen_model::model::{GraphormerConfig, ModelConfig};
use synthgen_model::template::testmesh::{mirrored, tube};
use synthgen_model::template::{TemplateConfig, TemplateSet};
use synthgen_model::train::{TrainConfig, Trainer};
use synthgen_model::transformer::EncoderConfig;

fn main() {
    let device = Device::default();
    let template = TemplateConfig { clusters: 3, subsample_stride: 4, level_sizes: vec![16, 36, 72], ..Default::default() };
    let right = tube(12, 12);
    let set = TemplateSet::compute([&mirrored(&right), &right], &template).expect("templates");
    let config = TrainConfig {
        model: ModelConfig::SpectralGraphormer(GraphormerConfig {
            backbone: ResNetDepth::ResNet18,
            dilate_last_stage: false,
            template,
            fusion: FusionConfig { channels: 64, ..FusionConfig::default() },
            encoder: EncoderConfig::with_widths(&[64, 32, 16], &[2, 2, 2], &[32, 16, 3], 2),
            shared_decoder: false,
            regions_per_hand: false,
            norm: synthgen_model::norm::NormKind::Batch,
        }),
        ..Default::default()
    };
    let (b, n, s) = (2, 2, 64);
    let v: usize = set.hands.iter().map(|h| h.vertex_count()).sum();
    let eye: Vec<f32> = (0..b * n).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect();
    let batch = Batch {
        images: Tensor::random([b, n, 3, s, s], burn::tensor::Distribution::Default, &device),
        vertices: Tensor::random([b, v, 3], burn::tensor::Distribution::Default, &device).add_scalar(0.4),
        cameras: Cameras {
            rotation: Tensor::from_data(TensorData::new(eye, [b, n, 3, 3]), &device),
            translation: Tensor::zeros([b, n, 3], &device),
            intrinsics: Tensor::from_data(
                TensorData::new((0..b * n).flat_map(|_| [64.0f32, 64.0, 32.0, 32.0]).collect::<Vec<_>>(), [b, n, 4]),
                &device,
            ),
        },
    };
    let mut trainer =
        Trainer::new(config, set.clone(), LabelModels { mean_mesh: MeanMesh::of_templates(&set), joints: None, pca: None, rig: None }, 0, &device)
            .expect("model");
    trainer.step(&batch);
    let steps = 10;
    let start = Instant::now();
    for _ in 0..steps {
        trainer.step(&batch);
    }
    let secs = start.elapsed().as_secs_f64();
    println!("{:.2} samples/s ({:.3} s/step, batch {b} × {n} views at {s}²)", (steps * b) as f64 / secs, secs / steps as f64);
}
