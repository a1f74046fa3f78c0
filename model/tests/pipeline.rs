//! End-to-end behaviour of the networks at small sizes: shapes through every architecture,
//! training on one fixed batch, checkpoint round trips.

use burn::prelude::*;
use synthgen_model::backbone::ResNetDepth;
use synthgen_model::baselines::{MetroConfig, ParametricConfig, PcaModel};
use synthgen_model::data::{RigCamera, RigCameras};
use synthgen_model::fusion::FusionConfig;
use synthgen_model::label_models::{LabelModels, MeanMesh};
use synthgen_model::loss::{Batch, Cameras};
use synthgen_model::model::{GraphormerConfig, HandNet, ModelConfig};
use synthgen_model::run_dir::{MetricsLog, RunFiles, TrainedRun};
use synthgen_model::template::testmesh::{mirrored, tube};
use synthgen_model::template::{SpectralFilter, TemplateConfig, TemplateSet};
use synthgen_model::train::{TrainConfig, Trainer};
use synthgen_model::transformer::EncoderConfig;
use synthgen_model::ModelError;

/// burn's CPU generator, which draws initial weights and dropout masks, is one per process:
/// tests that build networks take turns, so that a seeded test draws only its own numbers.
fn generator_turn() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn template_config(filter: SpectralFilter) -> TemplateConfig {
    TemplateConfig { clusters: 3, subsample_stride: 4, level_sizes: vec![16, 36, 72], filter, ..Default::default() }
}

/// Two mirrored 144-vertex tubes: 36 tokens and levels 16/36/72 per hand.
fn templates(filter: SpectralFilter) -> TemplateSet {
    let right = tube(12, 12);
    TemplateSet::compute([&mirrored(&right), &right], &template_config(filter)).unwrap()
}

fn tiny_encoder() -> EncoderConfig {
    EncoderConfig { dropout: 0.0, ..EncoderConfig::with_widths(&[16, 16, 8], &[2, 2, 2], &[16, 8, 3], 1) }
}

fn graphormer(filter: SpectralFilter) -> GraphormerConfig {
    GraphormerConfig {
        backbone: ResNetDepth::ResNet18,
        dilate_last_stage: false,
        template: template_config(filter),
        fusion: FusionConfig { channels: 16, ..FusionConfig::default() },
        encoder: tiny_encoder(),
        shared_decoder: false,
        regions_per_hand: false,
        norm: synthgen_model::norm::NormKind::Group,
    }
}

/// A fixed batch: B = 2 samples of N = 2 views at 64×64, hands 40 cm in front of the rig.
fn batch(set: &TemplateSet, device: &Device) -> Batch {
    let (b, n, s) = (2, 2, 64);
    let images: Vec<f32> = (0..b * n * 3 * s * s).map(|i| (i as f32 * 0.618).sin() * (i % 97) as f32 / 97.0).collect();
    let mut vertices = Vec::new();
    for sample in 0..b {
        for hand in &set.hands {
            for p in &hand.positions {
                vertices.extend([p[0] + 0.05 * sample as f32, p[1] - 0.02 * sample as f32, p[2] + 0.4]);
            }
        }
    }
    let v = vertices.len() / 3 / b;
    let eye: Vec<f32> = (0..b * n).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect();
    let t: Vec<f32> = (0..b * n).flat_map(|i| [if i % 2 == 0 { 0.03 } else { -0.03 }, 0.0, 0.0]).collect();
    let k: Vec<f32> = (0..b * n).flat_map(|_| [64.0, 64.0, 32.0, 32.0]).collect();
    Batch {
        images: Tensor::from_data(TensorData::new(images, [b, n, 3, s, s]), device),
        vertices: Tensor::from_data(TensorData::new(vertices, [b, v, 3]), device),
        cameras: Cameras {
            rotation: Tensor::from_data(TensorData::new(eye, [b, n, 3, 3]), device),
            translation: Tensor::from_data(TensorData::new(t, [b, n, 3]), device),
            intrinsics: Tensor::from_data(TensorData::new(k, [b, n, 4]), device),
        },
    }
}

/// Label models with the templates as the mean mesh (the batch's hands are 40 cm away from it).
fn labels(set: &TemplateSet, pca: Option<PcaModel>) -> LabelModels {
    LabelModels { mean_mesh: MeanMesh::of_templates(set), joints: None, pca, rig: None }
}

fn pca(set: &TemplateSet, count: usize) -> PcaModel {
    let meshes: Vec<Vec<f32>> = (0..count + 2)
        .map(|i| set.hands[1].positions.iter().flat_map(|p| [p[0], p[1] * (1.0 + 0.05 * i as f32), p[2] + 0.4 + 0.01 * i as f32]).collect())
        .collect();
    PcaModel::fit(&meshes, count).unwrap()
}

/// The batch's cameras as a rig: both 3 cm off the rig origin along x, f = the image side.
fn batch_rig() -> RigCameras {
    let camera = |x: f32| RigCamera {
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [x, 0.0, 0.0],
        intrinsics: [1.0, 1.0, 0.5, 0.5],
    };
    RigCameras { cameras: vec![camera(0.03), camera(-0.03)] }
}

#[test]
fn a_triangulating_network_needs_its_rig_and_trains_on_it() {
    let _turn = generator_turn();
    let device = Device::default();
    let set = templates(SpectralFilter::default());
    let mut config = GraphormerConfig { regions_per_hand: true, ..graphormer(SpectralFilter::default()) };
    config.fusion.triangulate = true;
    let build = |config: &GraphormerConfig, rig: Option<RigCameras>| {
        HandNet::new(&ModelConfig::SpectralGraphormer(config.clone()), &set, &LabelModels { rig, ..labels(&set, None) }, &device)
    };
    assert!(matches!(build(&config, None), Err(ModelError::MissingRig)));
    let three = RigCameras { cameras: [batch_rig().cameras, vec![batch_rig().cameras[0].clone()]].concat() };
    assert!(matches!(build(&config, Some(three)), Err(ModelError::RigViews { views: 2, cameras: 3 })));
    let mut blind = config.clone();
    blind.fusion.image_position = false;
    assert!(matches!(build(&blind, Some(batch_rig())), Err(ModelError::TriangulateWithoutPositions)));

    // Three more channels per region, finite, and the network still starts at its base mesh
    // and trains.
    let net = build(&config, Some(batch_rig())).unwrap();
    let HandNet::SpectralGraphormer(graphormer_net) = &net else { unreachable!() };
    let b = batch(&set, &device);
    let regions = graphormer_net.stages(b.images.clone()).regions;
    assert_eq!(regions.dims(), [2, 6, 16 + 4 + 3]);
    assert!(regions.into_data().try_into_vec::<f32>().unwrap().iter().all(|v| v.is_finite()));
    assert_eq!(graphormer_net.coarse(b.images.clone()).abs().max().into_scalar::<f32>(), 0.0);
    let train =
        TrainConfig { model: ModelConfig::SpectralGraphormer(config), learning_rate: 1e-3, batch_size: 2, image_size: 64, ..TrainConfig::default() };
    let mut trainer = Trainer::new(train, set.clone(), LabelModels { rig: Some(batch_rig()), ..labels(&set, None) }, 0, &device).unwrap();
    let first = trainer.step(&b).vertices;
    let last = (0..20).map(|_| trainer.step(&b).vertices).last().unwrap();
    assert!(last < 0.8 * first, "3D loss {first} → {last}");
}

#[test]
fn every_architecture_maps_views_to_both_hands_vertices() {
    let _turn = generator_turn();
    let device = Device::default();
    let set = templates(SpectralFilter::default());
    let b = batch(&set, &device);
    let configs = [
        ModelConfig::SpectralGraphormer(graphormer(SpectralFilter::default())),
        ModelConfig::Metro(MetroConfig {
            backbone: ResNetDepth::ResNet18,
            template: template_config(SpectralFilter::default()),
            encoder: tiny_encoder(),
            ..Default::default()
        }),
        ModelConfig::Parametric(ParametricConfig {
            backbone: ResNetDepth::ResNet18,
            template: template_config(SpectralFilter::default()),
            hidden: vec![32, 16],
            components: 4,
        }),
    ];
    let with_pca = labels(&set, Some(pca(&set, 4)));
    for config in &configs {
        let net = HandNet::new(config, &set, &with_pca, &device).unwrap();
        assert_eq!(net.forward(b.images.clone()).dims(), [2, 288, 3], "{config:?}");
    }
    // K region features per hand: 2K attention masks.
    let per_hand = GraphormerConfig { regions_per_hand: true, ..graphormer(SpectralFilter::default()) };
    let net = HandNet::new(&ModelConfig::SpectralGraphormer(per_hand), &set, &labels(&set, None), &device).unwrap();
    assert_eq!(net.forward(b.images.clone()).dims(), [2, 288, 3]);
    // The untrained network predicts its base mesh exactly (offsets start at zero).
    let HandNet::SpectralGraphormer(graphormer_net) = &net else { unreachable!() };
    let coarse = graphormer_net.coarse(b.images.clone()).abs().max().into_scalar::<f32>();
    assert_eq!(coarse, 0.0);
    let base: Vec<f32> = MeanMesh::of_templates(&set).flat();
    let out = net.forward(b.images.clone()).slice([0..1, 0..288, 0..3]).into_data().try_into_vec::<f32>().unwrap();
    assert!(out.iter().zip(&base).all(|(a, b)| (a - b).abs() < 1e-6), "the untrained output is the mean mesh");
    // The fixed filters and the FC-only decoder build and run as well.
    for filter in [SpectralFilter::Gaussian { sigma: 0.5 }, SpectralFilter::Laplacian { tolerance: 1e-3 }, SpectralFilter::None] {
        let set = templates(filter.clone());
        let net = HandNet::new(&ModelConfig::SpectralGraphormer(graphormer(filter)), &set, &labels(&set, None), &device).unwrap();
        assert_eq!(net.forward(b.images.clone()).dims(), [2, 288, 3]);
    }
}

#[test]
fn training_on_a_fixed_batch_drives_the_loss_down_tenfold() {
    let _turn = generator_turn();
    let device = Device::default();
    let set = templates(SpectralFilter::default());
    let b = batch(&set, &device);
    let config =
        TrainConfig { model: ModelConfig::SpectralGraphormer(graphormer(SpectralFilter::default())), learning_rate: 1e-3, ..Default::default() };
    let mut trainer = Trainer::new(config, set.clone(), labels(&set, None), 0, &device).unwrap();
    let first = trainer.step(&b).loss;
    let mut best = first;
    for _ in 0..300 {
        best = best.min(trainer.step(&b).loss);
        if best < first / 10.0 {
            break;
        }
    }
    assert!(best < first / 10.0, "loss went from {first} to {best} in {} steps", trainer.step);
}

/// The initial weights are a function of the seed: two trainers of one seed take the same
/// steps, another seed starts elsewhere.
#[test]
fn a_seed_fixes_the_initial_weights_and_so_the_steps() {
    let _turn = generator_turn();
    let device = Device::default();
    let set = templates(SpectralFilter::default());
    let b = batch(&set, &device);
    let config = TrainConfig { model: ModelConfig::SpectralGraphormer(graphormer(SpectralFilter::default())), ..Default::default() };
    let run = |seed: u64| {
        let mut trainer = Trainer::new(config.clone(), set.clone(), labels(&set, None), seed, &device).unwrap();
        let losses: Vec<f32> = (0..2).map(|_| trainer.step(&b).loss).collect();
        (losses, trainer.predict(b.images.clone()).into_data().try_into_vec::<f32>().unwrap())
    };
    let first = run(7);
    let again = run(7);
    assert_eq!(again.0, first.0, "same seed, same losses");
    assert_eq!(again.1, first.1, "same seed, same weights and steps");
    assert_ne!(run(8).1, first.1, "another seed, other weights");
}

#[test]
fn checkpoint_save_then_load_gives_identical_outputs() {
    let _turn = generator_turn();
    let device = Device::default();
    let set = templates(SpectralFilter::default());
    let b = batch(&set, &device);
    let dir = tempfile::tempdir().unwrap();
    let config = TrainConfig {
        model: ModelConfig::Parametric(ParametricConfig {
            backbone: ResNetDepth::ResNet18,
            template: template_config(SpectralFilter::default()),
            hidden: vec![32, 16],
            components: 4,
        }),
        ..Default::default()
    };
    for model in [ModelConfig::SpectralGraphormer(graphormer(SpectralFilter::default())), config.model.clone()] {
        let mut trainer = Trainer::new(TrainConfig { model, ..config.clone() }, set.clone(), labels(&set, Some(pca(&set, 4))), 0, &device).unwrap();
        // A new run in the same directory (step 0) starts the log afresh.
        let mut log = MetricsLog::open_at(dir.path(), trainer.step).unwrap();
        for _ in 0..2 {
            log.append(&trainer.step(&b)).unwrap();
        }
        trainer.save(dir.path()).unwrap();
        let before = trainer.predict(b.images.clone()).into_data().try_into_vec::<f32>().unwrap();

        let loaded = TrainedRun::load(dir.path(), &device).unwrap();
        assert_eq!(loaded.templates, set, "the run carries its templates");
        let after = loaded.model.forward(b.images.clone()).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(before, after);

        let mut resumed = Trainer::resume(dir.path(), &device).unwrap();
        assert_eq!(resumed.step, 2);
        assert_eq!(resumed.predict(b.images.clone()).into_data().try_into_vec::<f32>().unwrap(), before);

        // Checkpointing a resumed run replaces the weights and the step, not the run's
        // constant files (each write is a rename, so a rewritten file has a new inode).
        let inode = |name: &str| std::os::unix::fs::MetadataExt::ino(&std::fs::metadata(dir.path().join(name)).unwrap());
        let constants = [RunFiles::CONFIG, RunFiles::TEMPLATES].map(inode);
        assert!(resumed.is_saved_in(dir.path()));
        resumed.step(&b);
        assert!(!resumed.is_saved_in(dir.path()), "step 3 is not saved yet");
        resumed.save(dir.path()).unwrap();
        assert!(resumed.is_saved_in(dir.path()) && !resumed.is_saved_in(&dir.path().join("other")));
        assert_eq!([RunFiles::CONFIG, RunFiles::TEMPLATES].map(inode), constants);
        assert_eq!(Trainer::resume(dir.path(), &device).unwrap().step, 3);
        let log = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
        assert_eq!(log.lines().count(), 2);
        assert!(log.lines().all(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"].is_number()));
    }
}

/// `eval --refine`'s step on a known case: two closed spheres (2 cm radius) as the "hands",
/// predicted overlapping by 1 cm, are pushed apart with the report before and after; a
/// prediction far larger than its template is left alone.
#[test]
fn refining_a_prediction_separates_overlapping_hands_and_skips_non_hands() {
    let _turn = generator_turn();
    use handmesh::shapes::icosphere;
    use synthgen_model::evaluate::refine_prediction;
    let sphere = icosphere([0.0; 3], 0.02, 3);
    let config = TemplateConfig { clusters: 3, subsample_stride: 10, level_sizes: vec![80, 160, 320], ..Default::default() };
    let set = TemplateSet::compute([&sphere, &sphere], &config).unwrap();
    let shifted = |dx: f32| sphere.positions.iter().map(|p| [p[0] + dx, p[1], p[2]]).collect::<Vec<_>>();
    let refine = handmesh::RefineConfig { voxel_sizes: vec![0.005], ..Default::default() };
    let (hands, report) = refine_prediction(&set, [shifted(-0.015), shifted(0.015)], &refine).unwrap().expect("hand-sized");
    let depth = report.before.max_depth_mm();
    assert!(depth > 5.0, "1 cm overlap, depth {depth} mm");
    assert!(report.after.max_depth_mm() < 0.05 * depth, "{} mm left of {depth}", report.after.max_depth_mm());
    let gap = hands[1].iter().map(|p| p[0]).fold(f32::INFINITY, f32::min) - hands[0].iter().map(|p| p[0]).fold(f32::NEG_INFINITY, f32::max);
    assert!(gap > -0.001, "the spheres still overlap by {} mm", -gap * 1000.0);

    let huge: Vec<[f32; 3]> = sphere.positions.iter().map(|p| p.map(|c| c * 3.0)).collect();
    assert!(refine_prediction(&set, [huge, shifted(0.2)], &refine).unwrap().is_none());
}
