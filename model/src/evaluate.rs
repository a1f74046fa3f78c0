//! Evaluation of a trained run over batches of examples, beside the training mean mesh, and
//! optionally with every prediction refined (penetration and volume before and after).

use handmesh::{refine, RefineConfig, TriMesh};
use rayon::prelude::*;

use crate::data::{batch, Example};
use crate::metrics::{EvalReport, MetricSums, PlausibilitySums, RefinedReport, FRAME};
use crate::run_dir::TrainedRun;
use crate::template::TemplateSet;
use crate::ModelError;
use burn::prelude::Device;

/// Evaluates a run over chunks of examples (MPVE, PA-MPVPE, and MPJPE where the run has a
/// joint regressor). With `refine`, every prediction is also refined (samples in parallel)
/// and measured again, with its penetration and intersection volume before and after.
/// `progress` is called with the samples done so far.
pub fn evaluate(
    run: &TrainedRun,
    chunks: impl IntoIterator<Item = Vec<Example>>,
    refine_config: Option<&RefineConfig>,
    device: &Device,
    mut progress: impl FnMut(usize),
) -> Result<EvalReport, ModelError> {
    let split = run.templates.hands[0].vertex_count();
    let mean_mesh = {
        let mut both = run.labels.mean_mesh.vertices.clone();
        let right = both.split_off(split);
        [both, right]
    };
    let hands = run.config.model.hands();
    let (mut sums, mut refined_sums, mut mean_sums) = (MetricSums::new(hands), MetricSums::new(hands), MetricSums::new(hands));
    let (mut before, mut after) = (PlausibilitySums::default(), PlausibilitySums::default());
    let (mut resolved, mut skipped, mut refine_seconds) = (0, 0, 0.0);
    let add = |sums: &mut MetricSums, hands: &[Vec<[f32; 3]>; 2], example: &Example| {
        let predicted: Vec<[f32; 3]> = hands.iter().flatten().copied().collect();
        sums.add_vertices(&predicted, &triples(&example.vertices), split);
        if let Some(regressor) = &run.labels.joints {
            let joints: Vec<[f32; 3]> = (0..2).flat_map(|h| regressor.joints(h, &hands[h])).collect();
            sums.add_joints(&joints, &triples(&example.joints));
        }
    };
    let mut done = 0;
    for examples in chunks {
        let predicted = run.predict(batch(&examples, device).images);
        for (hands, example) in predicted.iter().zip(&examples) {
            add(&mut sums, hands, example);
            add(&mut mean_sums, &mean_mesh, example);
        }
        if let Some(config) = refine_config {
            let started = std::time::Instant::now();
            let outcomes: Vec<_> =
                predicted.into_par_iter().map(|hands| refine_prediction(&run.templates, hands, config)).collect::<Result<_, ModelError>>()?;
            refine_seconds += started.elapsed().as_secs_f64();
            for (outcome, example) in outcomes.iter().zip(&examples) {
                match outcome {
                    Some((hands, report)) => {
                        add(&mut refined_sums, hands, example);
                        before.add(&report.before);
                        after.add(&report.after);
                        resolved += usize::from(report.after.penetrating_vertices() == 0);
                    }
                    None => skipped += 1,
                }
            }
        }
        done += examples.len();
        progress(done);
    }
    let mut report =
        EvalReport { frame: FRAME.into(), hands, samples: sums.samples(), network: sums.metrics(), mean_mesh: mean_sums.metrics(), refined: None };
    if refine_config.is_some() {
        report.refined = Some(RefinedReport {
            metrics: refined_sums.metrics(),
            before: before.report(),
            after: after.report(),
            resolved,
            skipped,
            seconds_per_sample: refine_seconds / done.max(1) as f64,
        });
    }
    Ok(report)
}

/// How much larger than its template (bounding-box diagonal) a predicted hand may be and
/// still be refined.
pub const REFINE_MAX_SIZE_RATIO: f64 = 2.0;

/// Refines one prediction of both hands; `None` when a hand is not hand-sized (an untrained
/// or diverged network's crumpled, half-metre-wide mesh): refining it means nothing, and its
/// long triangles defeat the inside tests' BVH, so it would cost minutes.
pub fn refine_prediction(
    templates: &TemplateSet,
    hands: [Vec<[f32; 3]>; 2],
    config: &RefineConfig,
) -> Result<Option<([Vec<[f32; 3]>; 2], handmesh::RefineReport)>, ModelError> {
    let diagonal = |mesh: &TriMesh| mesh.bounding_box().map_or(0.0, |(lo, hi)| (0..3).map(|k| f64::from(hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt());
    let mut meshes = templates.meshes(hands);
    let template = templates.meshes([0, 1].map(|h| templates.hands[h].positions.clone()));
    if (0..2).any(|h| diagonal(&meshes[h]) > REFINE_MAX_SIZE_RATIO * diagonal(&template[h])) {
        return Ok(None);
    }
    let report = refine(&mut meshes, config)?;
    let [left, right] = meshes;
    Ok(Some(([left.positions, right.positions], report)))
}

fn triples(flat: &[f32]) -> Vec<[f32; 3]> {
    flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
