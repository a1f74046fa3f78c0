//! The figure of a [`DatasetStats`]: one PNG a person can read, a grid of titled panels with
//! labelled axes, top to bottom:
//!
//! 1. a header: the dataset, its frame, shard and camera counts and the headline rates;
//! 2. one small histogram per movable degree of freedom of the hand skeleton (share of the
//!    frames per angle, left and right hand overlaid), its [`JOINT_LIMITS`](crate::poses::JOINT_LIMITS)
//!    range white and the rest grey, with red lines at the limits;
//! 3. one heat map per camera of where the wrist keypoints fall in its image (left hand
//!    blue, right orange, both together their mix);
//! 4. keypoint visibility per keypoint, camera and hand; bounding-box sizes; environment map
//!    use;
//! 5. the arm push; the closest distance between the hands (contact); skin tone.
//!
//! Drawn with `plotters` into a pixel buffer and written with `image`, as the model's loss
//! curve is; the text uses the DejaVu Sans face embedded by the `dejavu` crate, so no system
//! font is needed. The colours of the hands are [`crate::preview`]'s.

use std::path::Path;
use std::sync::Once;

use image::RgbImage;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::{CameraStats, DatasetStats, Histogram, CONTACT_DISTANCE_M, DEFAULT_WORLD, GAP_RANGE_MM, PUSH_RANGE_MM};
use crate::dataset::DatasetError;

/// Width of the figure (px); its height follows from the panels.
pub const WIDTH: u32 = 2400;
const HEADER: u32 = 96;
const HEADING: u32 = 36;
const JOINT_COLUMNS: usize = 8;
const JOINT_PANEL_HEIGHT: u32 = 220;
const WIDE_PANEL_HEIGHT: u32 = 480;
const HEATMAP_COLUMNS: usize = 6;
const HEATMAP_MAX_WIDTH: u32 = 640;
/// Environment maps named one by one up to this many; beyond, their use is drawn sorted.
const NAMED_ENVIRONMENTS: usize = 24;

const LEFT: RGBColor = RGBColor(60, 140, 255);
const RIGHT: RGBColor = RGBColor(255, 140, 40);
const HANDS: [(RGBColor, &str); 2] = [(LEFT, "left hand"), (RIGHT, "right hand")];
const LIMIT: RGBColor = RGBColor(210, 30, 30);
const BEYOND: RGBColor = RGBColor(228, 228, 228);
/// One colour per camera (matplotlib's tab10), repeated past ten.
const CAMERA_COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Drawn = Result<(), Box<dyn std::error::Error + Send + Sync>>;

fn register_font() {
    static FONT: Once = Once::new();
    FONT.call_once(|| {
        // The embedded face is a valid TrueType font; a failure here would be a broken build.
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font does not parse"));
    });
}

fn font(size: u32) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", size).into_font())
}

/// A tick label with as many decimals as a span of `span` needs.
fn tick(value: f64, span: f64) -> String {
    let decimals = if span >= 20.0 {
        0
    } else if span >= 2.0 {
        1
    } else {
        2
    };
    format!("{value:.decimals$}")
}

fn percent(share: f64) -> String {
    format!("{:.1}%", 100.0 * share)
}

/// Short name of keypoint `k` for axis ticks: W, then finger letter and joint 1–4 from the palm.
fn keypoint_tick(k: usize) -> String {
    match k {
        0 => "W".to_owned(),
        k => format!("{}{}", ["T", "I", "M", "R", "L"][(k - 1) / 4], (k - 1) % 4 + 1),
    }
}

/// The panels' layout: heights of each block.
struct Layout {
    joint_rows: u32,
    heatmap_columns: usize,
    heatmap_rows: u32,
    heatmap_width: u32,
    heatmap_height: u32,
}

impl Layout {
    fn of(stats: &DatasetStats) -> Self {
        let cameras = stats.cameras.len().max(1);
        let heatmap_columns = cameras.min(HEATMAP_COLUMNS);
        let heatmap_width = (WIDTH / heatmap_columns as u32).min(HEATMAP_MAX_WIDTH);
        // The tallest camera sets the row height: plot area in the image's aspect, plus the
        // caption and the axes.
        let aspect = stats.cameras.iter().map(|c| f64::from(c.height) / f64::from(c.width.max(1))).fold(0.75, f64::max);
        Layout {
            joint_rows: stats.joint_angles.len().div_ceil(JOINT_COLUMNS) as u32,
            heatmap_columns,
            heatmap_rows: cameras.div_ceil(heatmap_columns) as u32,
            heatmap_width,
            heatmap_height: (f64::from(heatmap_width - 90) * aspect) as u32 + 100,
        }
    }

    fn height(&self) -> u32 {
        HEADER + HEADING + self.joint_rows * JOINT_PANEL_HEIGHT + HEADING + self.heatmap_rows * self.heatmap_height + 2 * WIDE_PANEL_HEIGHT
    }
}

/// The size (px) of `stats`' figure: [`WIDTH`] across, as tall as its panels need (more
/// degrees of freedom or cameras, more rows).
pub fn size(stats: &DatasetStats) -> (u32, u32) {
    (WIDTH, Layout::of(stats).height())
}

/// Draws `stats` as one figure, headed `title` (the dataset's path, say).
pub fn draw(stats: &DatasetStats, title: &str) -> Result<RgbImage, DatasetError> {
    register_font();
    let layout = Layout::of(stats);
    let size = size(stats);
    let mut pixels = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        draw_all(&root, stats, title, &layout).map_err(DatasetError::Figure)?;
        root.present().map_err(|e| DatasetError::Figure(e.into()))?;
    }
    Ok(RgbImage::from_raw(size.0, size.1, pixels).expect("a buffer of the figure's size"))
}

/// Draws `stats` (see [`draw`]) and writes it to `path` as PNG, atomically (a temporary file
/// renamed over it, so `path` is never half written). Returns the figure's size.
pub fn write_png(stats: &DatasetStats, title: &str, path: &Path) -> Result<(u32, u32), DatasetError> {
    let image = draw(stats, title)?;
    let mut png = std::io::Cursor::new(Vec::new());
    image.write_to(&mut png, image::ImageFormat::Png).map_err(|e| DatasetError::Figure(e.into()))?;
    dataset_spec::write_atomic(path, png.get_ref())?;
    Ok(image.dimensions())
}

fn draw_all(root: &Area, stats: &DatasetStats, title: &str, layout: &Layout) -> Drawn {
    root.fill(&WHITE)?;
    let rates = stats.rates();
    let (header, rest) = root.split_vertically(HEADER);
    header.draw_text(&format!("synthgen stats: {title}"), &font(30), (20, 14))?;
    let beyond: u64 = stats.joint_angles.iter().flat_map(|j| j.beyond_limits).sum();
    let summary = format!(
        "{} frames in {} shards, {} cameras.  Arms pushed apart in {} of the frames, hands in contact in {}; sleeves in {}; joint angles beyond their limits: {beyond}.",
        stats.frames,
        stats.shards,
        stats.cameras.len(),
        percent(rates.push),
        percent(rates.contact),
        percent(rates.sleeve)
    );
    header.draw_text(&summary, &font(19), (20, 58))?;

    let (heading, rest) = rest.split_vertically(HEADING);
    heading.draw_text(
        "Joint angles (degrees) against the joint limits (white inside, grey beyond, red lines at the limits): share of frames, blue left hand, orange right",
        &font(20),
        (20, 6),
    )?;
    let (joints, rest) = rest.split_vertically(layout.joint_rows * JOINT_PANEL_HEIGHT);
    let cells = joints.split_evenly((layout.joint_rows as usize, JOINT_COLUMNS));
    for (joint, cell) in stats.joint_angles.iter().zip(&cells) {
        let mut caption = format!("{} {}", joint.joint, joint.dof);
        let outside: u64 = joint.beyond_limits.iter().sum();
        if outside > 0 {
            caption.push_str(&format!(" ({outside} beyond)"));
        }
        let series = [(&joint.hands[0], LEFT, "left", false), (&joint.hands[1], RIGHT, "right", false)];
        let limits = (joint.limits_deg[0], joint.limits_deg[1]);
        histogram_panel(cell, &caption, "degrees", &series, Some(limits), &[limits.0, limits.1], Small::Yes)?;
    }

    let (heading, rest) = rest.split_vertically(HEADING);
    heading.draw_text(
        "Wrist keypoints in each camera's image (pixels): blue left hand, orange right, their mix where both fall; stronger colour, more frames",
        &font(20),
        (20, 6),
    )?;
    let (heatmaps, rest) = rest.split_vertically(layout.heatmap_rows * layout.heatmap_height);
    for (i, camera) in stats.cameras.iter().enumerate() {
        let (column, row) = ((i % layout.heatmap_columns) as u32, (i / layout.heatmap_columns) as u32);
        let x = column * layout.heatmap_width;
        let y = row * layout.heatmap_height;
        let cell = heatmaps.clone().shrink((x, y), (layout.heatmap_width, layout.heatmap_height));
        heatmap_panel(&cell, i, camera)?;
    }

    let (middle, bottom) = rest.split_vertically(WIDE_PANEL_HEIGHT);
    let panels = middle.split_evenly((1, 3));
    visibility_panel(&panels[0], stats)?;
    bbox_panel(&panels[1], stats)?;
    environment_panel(&panels[2], stats)?;

    let panels = bottom.split_evenly((1, 3));
    let push = &stats.push;
    let caption = format!(
        "Arm push (mm) of the pushed frames: {} of all frames, largest {:.1} mm{}",
        percent(rates.push),
        push.max_m * 1e3,
        if push.push_mm.above > 0 { format!(", {} beyond {PUSH_RANGE_MM} mm", push.push_mm.above) } else { String::new() }
    );
    histogram_panel(&panels[0], &caption, "push apart (mm)", &[(&push.push_mm, RGBColor(90, 90, 90), "push", false)], None, &[], Small::No)?;
    let gap = &stats.contact.gap_mm;
    let caption = format!(
        "Closest vertices of the two hands (mm): contact (< {} mm) in {}, {} beyond {GAP_RANGE_MM} mm",
        CONTACT_DISTANCE_M * 1e3,
        percent(rates.contact),
        percent(if gap.total() == 0 { 0.0 } else { gap.above as f64 / gap.total() as f64 })
    );
    histogram_panel(
        &panels[1],
        &caption,
        "distance (mm)",
        &[(gap, RGBColor(90, 90, 90), "closest distance", false)],
        None,
        &[CONTACT_DISTANCE_M * 1e3],
        Small::No,
    )?;
    let skin = [
        (&stats.scene.melanin, RGBColor(120, 75, 45), "melanin (skin tone: 0 light, 1 dark)", true),
        (&stats.scene.haemoglobin, RGBColor(200, 40, 60), "haemoglobin (redness)", true),
    ];
    histogram_panel(&panels[2], "Skin: share of frames per value", "value", &skin, None, &[], Small::No)?;
    Ok(())
}

/// Whether a panel is one of the small joint-angle ones (smaller text, fewer ticks).
#[derive(Clone, Copy, PartialEq)]
enum Small {
    Yes,
    No,
}

/// Histograms drawn as shares of their totals, each `(histogram, colour, label, legend)`;
/// `inside` marks a range drawn white with grey outside it; `marks` are red vertical lines.
fn histogram_panel(
    area: &Area,
    caption: &str,
    x_desc: &str,
    series: &[(&Histogram, RGBColor, &str, bool)],
    inside: Option<(f64, f64)>,
    marks: &[f64],
    small: Small,
) -> Drawn {
    let (lo, hi) = series.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (h, ..)| (lo.min(h.lo), hi.max(h.hi)));
    let share = |h: &Histogram, n: u64| if h.total() == 0 { 0.0 } else { n as f64 / h.total() as f64 };
    let top = series.iter().flat_map(|(h, ..)| h.counts.iter().map(|&n| share(h, n))).fold(0.0, f64::max);
    let top = if top > 0.0 { top * 1.12 } else { 1.0 };
    let (caption_size, label_size, margin) = if small == Small::Yes { (14, 11, 6) } else { (18, 14, 14) };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(caption_size))
        .margin(margin)
        .x_label_area_size(if small == Small::Yes { 30 } else { 44 })
        .y_label_area_size(if small == Small::Yes { 40 } else { 64 })
        .build_cartesian_2d(lo..hi, 0.0..top)?;
    if let Some((a, b)) = inside {
        for (x0, x1) in [(lo, a), (b, hi)] {
            chart.draw_series(std::iter::once(Rectangle::new([(x0, 0.0), (x1, top)], BEYOND.filled())))?;
        }
    }
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("share")
        .x_labels(if small == Small::Yes { 5 } else { 10 })
        .y_labels(if small == Small::Yes { 4 } else { 8 })
        .label_style(font(label_size))
        .axis_desc_style(font(label_size))
        .x_label_formatter(&|x| tick(*x, hi - lo))
        .y_label_formatter(&|y| tick(*y, top))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for &(histogram, colour, label, legend) in series {
        let bars = (0..histogram.counts.len()).map(|i| {
            let (x0, x1) = histogram.bin_range(i);
            Rectangle::new([(x0, 0.0), (x1, share(histogram, histogram.counts[i]))], colour.mix(0.3).filled())
        });
        chart.draw_series(bars)?;
        let mut outline = vec![(histogram.lo, 0.0)];
        for (i, &n) in histogram.counts.iter().enumerate() {
            let (x0, x1) = histogram.bin_range(i);
            outline.extend([(x0, share(histogram, n)), (x1, share(histogram, n))]);
        }
        outline.push((histogram.hi, 0.0));
        let drawn = chart.draw_series(LineSeries::new(outline, colour.stroke_width(2)))?;
        if legend {
            drawn.label(label).legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 18, y + 6)], colour.mix(0.6).filled()));
        }
    }
    for &x in marks {
        chart.draw_series(LineSeries::new([(x, 0.0), (x, top)], LIMIT.stroke_width(2)))?;
    }
    if series.iter().any(|s| s.3) {
        chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(font(label_size)).draw()?;
    }
    Ok(())
}

/// Where `camera`'s wrist keypoints fall, both hands in one map ([`LEFT`] and [`RIGHT`] mixed).
fn heatmap_panel(area: &Area, index: usize, camera: &CameraStats) -> Drawn {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    let away = |hand: usize| camera.wrist[hand].outside + camera.wrist[hand].unprojected;
    let caption =
        format!("cam{index} {} ({}×{} px); wrists outside the image: left {}, right {}", camera.name, camera.width, camera.height, away(0), away(1));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        // y grows downward, as in the image.
        .build_cartesian_2d(0.0..w, h..0.0)?;
    chart
        .configure_mesh()
        .x_desc("x (px)")
        .y_desc("y (px)")
        .x_label_formatter(&|x| tick(*x, w))
        .y_label_formatter(&|y| tick(*y, h))
        .label_style(font(13))
        .axis_desc_style(font(13))
        .disable_mesh()
        .draw()?;
    let [left, right] = &camera.wrist;
    let peak = left.counts.iter().chain(&right.counts).copied().max().unwrap_or(0).max(1) as f64;
    let (columns, rows) = (left.columns, left.rows);
    let cells = (0..rows).flat_map(|r| (0..columns).map(move |c| (r, c))).map(|(r, c)| {
        let i = r * columns + c;
        // Square root: a cell with a hundredth of the peak still shows.
        let (a, b) = ((left.counts[i] as f64 / peak).sqrt(), (right.counts[i] as f64 / peak).sqrt());
        let mix = |white: f64, l: u8, r: u8| {
            let with_left = white * (1.0 - a) + f64::from(l) * a;
            (with_left * (1.0 - b) + f64::from(r) * b).round() as u8
        };
        let colour = RGBColor(mix(255.0, LEFT.0, RIGHT.0), mix(255.0, LEFT.1, RIGHT.1), mix(255.0, LEFT.2, RIGHT.2));
        let (x0, y0) = (c as f64 * w / columns as f64, r as f64 * h / rows as f64);
        Rectangle::new([(x0, y0), (x0 + w / columns as f64, y0 + h / rows as f64)], colour.filled())
    });
    chart.draw_series(cells)?;
    chart.draw_series(std::iter::once(Rectangle::new([(0.0, 0.0), (w, h)], BLACK.stroke_width(1))))?;
    Ok(())
}

/// A line in `chart`: solid for the left hand, dashed for the right, labelled in the legend.
fn hand_line<'a, DB: DrawingBackend + 'a, X: Ranged<ValueType = V>, V: Clone + 'static>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, RangedCoordf64>>,
    points: Vec<(V, f64)>,
    colour: RGBColor,
    hand: usize,
    label: String,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    let style = colour.stroke_width(2);
    let drawn = match hand {
        0 => chart.draw_series(LineSeries::new(points, style))?,
        _ => chart.draw_series(DashedLineSeries::new(points, 8, 5, style))?,
    };
    drawn.label(label).legend(move |(x, y)| match hand {
        0 => PathElement::new(vec![(x, y), (x + 22, y)], style),
        _ => PathElement::new(vec![(x, y), (x + 8, y)], style),
    });
    Ok(())
}

/// Share of frames in which each keypoint is visible, per camera (colour) and hand (solid
/// left, dashed right).
fn visibility_panel(area: &Area, stats: &DatasetStats) -> Drawn {
    let rates = stats.rates();
    let mut chart = ChartBuilder::on(area)
        .caption("Keypoint visibility: share of frames seen (solid left hand, dashed right)", font(18))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0usize..20usize, 0.0..1.05)?;
    chart
        .configure_mesh()
        .x_desc("keypoint (W wrist; T I M R L thumb to little, 1 at the palm, 4 the tip)")
        .y_desc("visible")
        .x_labels(21)
        .x_label_formatter(&|&k| keypoint_tick(k))
        .label_style(font(13))
        .axis_desc_style(font(14))
        .draw()?;
    for (c, camera) in rates.cameras.iter().enumerate() {
        for (hand, (_, hand_name)) in HANDS.iter().enumerate() {
            let points = camera.visible[hand].iter().enumerate().map(|(k, &v)| (k, v)).collect();
            let label = format!("cam{c} {}, {hand_name}: mean {}", camera.name, percent(camera.visible_mean[hand]));
            hand_line(&mut chart, points, CAMERA_COLOURS[c % CAMERA_COLOURS.len()], hand, label)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(font(13))
        .draw()?;
    Ok(())
}

/// The longer side of each hand's bounding box, per camera and hand.
fn bbox_panel(area: &Area, stats: &DatasetStats) -> Drawn {
    let rates = stats.rates();
    let hi = stats.cameras.iter().map(|c| c.bbox_side_px[0].hi).fold(1.0, f64::max);
    let share = |h: &Histogram, n: u64| if h.total() == 0 { 0.0 } else { n as f64 / h.total() as f64 };
    let top =
        stats.cameras.iter().flat_map(|c| c.bbox_side_px.iter().flat_map(move |h| h.counts.iter().map(move |&n| share(h, n)))).fold(0.0, f64::max);
    let mut chart = ChartBuilder::on(area)
        .caption("Bounding boxes: longer side (px) where the hand is in view", font(18))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..hi, 0.0..(top * 1.12).max(0.01))?;
    chart
        .configure_mesh()
        .x_desc("longer side of the box (px)")
        .y_desc("share")
        .x_label_formatter(&|x| tick(*x, hi))
        .label_style(font(13))
        .axis_desc_style(font(14))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (c, camera) in stats.cameras.iter().enumerate() {
        for (hand, (_, hand_name)) in HANDS.iter().enumerate() {
            let histogram = &camera.bbox_side_px[hand];
            let mut steps = Vec::new();
            for (i, &n) in histogram.counts.iter().enumerate() {
                let (x0, x1) = histogram.bin_range(i);
                steps.extend([(x0, share(histogram, n)), (x1, share(histogram, n))]);
            }
            let label = format!("cam{c} {}, {hand_name}: in view {}", camera.name, percent(rates.cameras[c].bbox_present[hand]));
            hand_line(&mut chart, steps, CAMERA_COLOURS[c % CAMERA_COLOURS.len()], hand, label)?;
        }
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).label_font(font(13)).draw()?;
    Ok(())
}

/// Frames per environment map: one named bar each, or their use sorted when there are many.
fn environment_panel(area: &Area, stats: &DatasetStats) -> Drawn {
    let rates = stats.rates();
    let scene = &stats.scene;
    let plated: u64 = scene.plates.values().sum();
    let caption = format!(
        "Environment maps: share of frames (sleeves {}, background plates {})",
        percent(rates.sleeve),
        percent(if stats.frames == 0 { 0.0 } else { plated as f64 / stats.frames as f64 })
    );
    let share = |n: u64| if stats.frames == 0 { 0.0 } else { n as f64 / stats.frames as f64 };
    let mut used: Vec<(&str, u64)> = scene.environments.iter().map(|(id, &n)| (id.as_str(), n)).collect();
    // A default world that no frame used is not worth a bar.
    used.retain(|&(id, n)| id != DEFAULT_WORLD || n > 0);
    let named = used.len() <= NAMED_ENVIRONMENTS;
    if !named {
        used.sort_by_key(|&(_, n)| std::cmp::Reverse(n));
    }
    let top = used.iter().map(|&(_, n)| share(n)).fold(0.0, f64::max);
    let count = used.len().max(1);
    let longest = used.iter().map(|(id, _)| id.chars().count()).max().unwrap_or(4) as u32;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(18))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(if named { (longest * 8 + 20).clamp(60, 260) } else { 64 })
        .build_cartesian_2d(0.0..(top * 1.15).max(0.01), (0..count).into_segmented())?;
    let names: Vec<&str> = used.iter().map(|(id, _)| *id).collect();
    let y_desc = if named { "environment map".to_owned() } else { format!("{} environment maps, by use", used.len()) };
    chart
        .configure_mesh()
        .x_desc("share of frames")
        .y_desc(y_desc)
        .y_labels(if named { count } else { 10 })
        .y_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) | SegmentValue::Exact(i) if named => names.get(*i).map_or(String::new(), |n| n.to_string()),
            SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => format!("{}", i + 1),
            SegmentValue::Last => String::new(),
        })
        .label_style(font(13))
        .axis_desc_style(font(14))
        .disable_y_mesh()
        .draw()?;
    let bars = used.iter().enumerate().map(|(i, &(_, n))| {
        let mut bar = Rectangle::new([(0.0, SegmentValue::Exact(i)), (share(n), SegmentValue::Exact(i + 1))], RGBColor(90, 140, 90).filled());
        bar.set_margin(2, 2, 0, 0);
        bar
    });
    chart.draw_series(bars)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keypoint_ticks_name_the_finger_and_the_joint() {
        let ticks: Vec<String> = (0..21).map(keypoint_tick).collect();
        assert_eq!(&ticks[..6], ["W", "T1", "T2", "T3", "T4", "I1"]);
        assert_eq!(ticks[20], "L4");
    }

    /// An empty dataset's figure still draws (every share is 0, no division by zero).
    #[test]
    fn the_figure_of_nothing_counted_draws() {
        let image = draw(&DatasetStats::new(&["a".to_owned()]), "empty").unwrap();
        assert_eq!(image.width(), WIDTH);
    }
}
