//! The loss curve of a run as a PNG: each logged loss term against the step, log-scaled.
//!
//! Drawn with `plotters` into a pixel buffer and written with `image`; the text uses the
//! DejaVu Sans face embedded by the `dejavu` crate, so no system font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::train::StepMetrics;
use crate::ModelError;

const SIZE: (u32, u32) = (960, 540);

fn register_font() {
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        // The embedded face is a valid TrueType font; a failure here would be a broken build.
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font does not parse"));
    });
}

/// Plots `metrics` (steps in any order; the last record of a step wins, as after a resume
/// from an earlier checkpoint) to `path`.
pub fn plot_loss_curve(metrics: &[StepMetrics], path: &Path) -> Result<(), ModelError> {
    register_font();
    let mut by_step = std::collections::BTreeMap::new();
    for m in metrics {
        by_step.insert(m.step, m);
    }
    let series: [(&str, fn(&StepMetrics) -> f32, RGBColor); 5] = [
        ("total", |m| m.loss, BLACK),
        ("3D vertices", |m| m.vertices, RGBColor(31, 119, 180)),
        ("2D reprojection", |m| m.reprojection, RGBColor(255, 127, 14)),
        ("edge length", |m| m.edge, RGBColor(44, 160, 44)),
        ("attention", |m| m.attention, RGBColor(148, 103, 189)),
    ];
    let positive = || by_step.values().flat_map(|m| series.iter().map(move |s| s.1(m))).filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = positive().fold((f32::INFINITY, 0f32), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let last = by_step.keys().next_back().copied().unwrap_or(1).max(2);
    let (lo, hi) = if lo.is_finite() { (lo * 0.8, hi * 1.25) } else { (1e-3, 1.0) };

    let mut pixels = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    let draw = |pixels: &mut [u8]| -> Result<(), crate::Cause> {
        let root = BitMapBackend::with_buffer(pixels, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("training loss", ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(1u64..last, (lo..hi).log_scale())?;
        chart.configure_mesh().x_desc("step").y_desc("loss").label_style(("sans-serif", 14)).draw()?;
        for (name, value, colour) in series {
            let points: Vec<(u64, f32)> = by_step.values().map(|m| (m.step, value(m))).filter(|(_, v)| *v > 0.0 && v.is_finite()).collect();
            // A term that is not weighted (0 at every step) gets no legend entry either.
            if points.is_empty() {
                continue;
            }
            chart
                .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).label_font(("sans-serif", 14)).draw()?;
        root.present()?;
        Ok(())
    };
    draw(&mut pixels).map_err(|source| ModelError::Plot { path: path.into(), source })?;
    let image = image::RgbImage::from_raw(SIZE.0, SIZE.1, pixels).expect("buffer of the plot's size");
    let mut png = std::io::Cursor::new(Vec::new());
    image.write_to(&mut png, image::ImageFormat::Png).map_err(|e| ModelError::Plot { path: path.into(), source: e.into() })?;
    Ok(dataset_spec::write_atomic(path, png.get_ref())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The PNG exists, has the plot's size, and the curves put colour on the white canvas.
    #[test]
    fn plots_a_decreasing_loss() {
        let metrics: Vec<StepMetrics> = (1..=50)
            .map(|step| {
                let x = 10.0 / step as f32;
                StepMetrics {
                    step,
                    loss: 3.0 * x,
                    vertices: x,
                    reprojection: 1.5 * x,
                    edge: 0.5 * x,
                    attention: 0.0,
                    seconds: 1.0,
                    learning_rate: 1e-4,
                }
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("loss.png");
        plot_loss_curve(&metrics, &path).unwrap();
        let image = image::open(&path).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), SIZE);
        let orange = image.pixels().filter(|p| p.0 == [255, 127, 14]).count();
        assert!(orange > 100, "{orange} pixels of the reprojection curve");
    }
}
