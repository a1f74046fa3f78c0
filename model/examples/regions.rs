//! How well a triangulating run's masks place its regions: on a split, the error of every
//! region's triangulated point (`fusion.triangulate`) against where the labels put it (the
//! mean of the anchors its masks are trained on), per axis of the rig frame, beside the same
//! error of the training mean mesh's region points (what a network without the images knows):
//!
//! `cargo run --release -p synthgen-model --example regions -- RUN DATASET [--split test]`
//!
//! Regions that a view does not see have arbitrary mask centres there; the figures are the
//! median and the mean of all regions of all samples, so such outliers show as a mean far
//! above the median.

use std::path::PathBuf;

use burn::prelude::*;
use synthgen_model::data::{batch, Example, ShardList};
use synthgen_model::loss::RegionAnchors;
use synthgen_model::model::{HandNet, ModelConfig};
use synthgen_model::run_dir::TrainedRun;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: regions RUN DATASET [--split NAME]";
    let run_dir = PathBuf::from(args.next().ok_or(usage)?);
    let data = PathBuf::from(args.next().ok_or(usage)?);
    let split = match (args.next().as_deref(), args.next()) {
        (Some("--split"), Some(name)) => Some(name),
        (None, _) => None,
        _ => return Err(usage.into()),
    };
    let device = Device::default();
    let run = TrainedRun::load(&run_dir, &device)?;
    let (HandNet::SpectralGraphormer(net), ModelConfig::SpectralGraphormer(config)) = (&run.model, &run.config.model) else {
        return Err("the run is not a Spectral Graphormer".into());
    };
    let triangulation = net.triangulation.as_ref().ok_or("the run does not triangulate (fusion.triangulate = false)")?;
    let anchors = RegionAnchors::new(&run.templates, config.regions_per_hand, &device);
    let mean: Vec<f32> = run.labels.mean_mesh.flat();
    let vertices = mean.len() / 3;
    let mean_points = anchors.region_points(Tensor::<3>::from_data(TensorData::new(mean, [1, vertices, 3]), &device));
    let list = ShardList::open(&data, split.as_deref())?;
    let (mut network, mut reference) = (Vec::new(), Vec::new());
    let samples: Vec<_> = list.samples().collect::<Result<_, _>>()?;
    for chunk in samples.chunks(16) {
        let examples = chunk.iter().map(|s| Example::from_sample(s, run.config.image_size)).collect::<Result<Vec<_>, _>>()?;
        let batch = batch(&examples, &device);
        let views = examples[0].views;
        let regions = net.stages(batch.images.clone()).regions;
        let [b, r, c] = regions.dims();
        let centres = regions.slice([0..b, 0..r, c - 3 - 2 * views..c - 3]);
        let truth = anchors.region_points(batch.vertices.clone());
        let error = |points: Tensor<3>| (points - truth.clone()).abs().into_data().try_into_vec::<f32>().unwrap();
        network.extend(error(triangulation.points(centres)));
        reference.extend(error(mean_points.clone().repeat_dim(0, b)));
    }
    println!("{} regions of {} samples, error in mm along x / y / z of the rig frame (median, mean):", network.len() / 3, samples.len());
    for (name, errors) in [("triangulated", &network), ("mean mesh", &reference)] {
        let axis = |k: usize| {
            let mut e: Vec<f32> = errors.iter().skip(k).step_by(3).map(|v| v * 1000.0).collect();
            e.sort_by(f32::total_cmp);
            (e[e.len() / 2], e.iter().sum::<f32>() / e.len() as f32)
        };
        let [x, y, z] = [0, 1, 2].map(axis);
        println!("  {name:>12}: x {:.1} ({:.1})  y {:.1} ({:.1})  z {:.1} ({:.1})", x.0, x.1, y.0, y.1, z.0, z.1);
    }
    Ok(())
}
