//! Contact sheets of a rendered dataset: every camera's image of a few frames with the
//! labels drawn over it (mask tint, 2D skeleton, keypoint visibility), to check at a glance
//! that labels and pixels agree, or as rendered, to judge the pixels themselves.
//!
//! The two drawing primitives (a disc, a line) are written here: `imageproc` would do
//! them, but pulls in a second `nalgebra` for two functions.

use anyhow::{Context, Result};
use dataset_spec::{FrameLabels, Sample};
use image::{Rgb, RgbImage};

/// Parent keypoint of each keypoint (21, in the dataset's order), for the 2D skeleton.
const KEYPOINT_PARENT: [usize; 21] = [0, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19];
/// Mask tint and bone colour of the left and right hand.
const HAND_COLOUR: [[u8; 3]; 2] = [[60, 140, 255], [255, 140, 40]];
const VISIBLE: [u8; 3] = [40, 230, 60];
const OCCLUDED: [u8; 3] = [230, 40, 40];
/// Share of the hand colour in a tinted mask pixel.
const TINT: f32 = 0.35;

/// Tiles in a row of a sheet at most: a rig of more cameras (studio-18) wraps each frame
/// onto several rows.
const MAX_TILES_PER_ROW: usize = 6;

/// What a tile of a contact sheet shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tile {
    /// The camera's image with its labels drawn over it.
    Labelled,
    /// The camera's image as rendered.
    Raw,
}

/// One tile per camera of each sample, cameras left to right (wrapped after
/// [`MAX_TILES_PER_ROW`]), samples top to bottom.
pub fn contact_sheet(samples: &[Sample], tile: Tile) -> Result<RgbImage> {
    let mut rows = Vec::new();
    for sample in samples {
        let labels: FrameLabels = sample.labels().context("reading the labels")?;
        let tiles = (0..labels.cameras.len())
            .map(|c| match tile {
                Tile::Labelled => annotated(sample, &labels, c),
                Tile::Raw => Ok(sample.rgb(u8::try_from(c)?)?),
            })
            .collect::<Result<Vec<_>>>()
            .with_context(|| format!("sample {}", sample.key()))?;
        let mut tiles = tiles.into_iter().peekable();
        while tiles.peek().is_some() {
            rows.push(tiles.by_ref().take(MAX_TILES_PER_ROW).collect::<Vec<_>>());
        }
    }
    let width = rows.iter().map(|r| r.iter().map(RgbImage::width).sum::<u32>()).max().unwrap_or(0);
    let height: u32 = rows.iter().map(|r| r.iter().map(RgbImage::height).max().unwrap_or(0)).sum();
    let mut sheet = RgbImage::new(width.max(1), height.max(1));
    let mut y = 0;
    for row in &rows {
        let mut x = 0;
        for tile in row {
            image::imageops::replace(&mut sheet, tile, i64::from(x), i64::from(y));
            x += tile.width();
        }
        y += row.iter().map(RgbImage::height).max().unwrap_or(0);
    }
    Ok(sheet)
}

/// Camera `camera`'s image with its mask tinted and the keypoints drawn: bones in the
/// hand's colour, joints green where visible and red where occluded.
fn annotated(sample: &Sample, labels: &FrameLabels, camera: usize) -> Result<RgbImage> {
    let c = u8::try_from(camera)?;
    let mut image = sample.rgb(c)?;
    let mask = sample.mask(c)?;
    for (pixel, m) in image.pixels_mut().zip(mask.pixels()) {
        if let Some(colour) = HAND_COLOUR.get(usize::from(m.0[0]).wrapping_sub(1)) {
            for (p, &h) in pixel.0.iter_mut().zip(colour) {
                *p = (f32::from(*p) * (1.0 - TINT) + f32::from(h) * TINT) as u8;
            }
        }
    }
    let cam = &labels.cameras[camera];
    let radius = (image.width().max(image.height()) as f64 / 200.0).max(1.0);
    for h in 0..2 {
        let points = &cam.keypoints_2d[h];
        for (k, &parent) in KEYPOINT_PARENT.iter().enumerate().skip(1) {
            if let (Some(a), Some(b)) = (points[k], points[parent]) {
                line(&mut image, a, b, HAND_COLOUR[h]);
            }
        }
        for (k, point) in points.iter().enumerate() {
            if let Some(p) = point {
                disc(&mut image, *p, radius, if cam.keypoints_visible[h][k] { VISIBLE } else { OCCLUDED });
            }
        }
    }
    Ok(image)
}

/// Sets a pixel given by its integer coordinates when it is on the image.
fn put(image: &mut RgbImage, x: i64, y: i64, colour: [u8; 3]) {
    if x >= 0 && y >= 0 && x < i64::from(image.width()) && y < i64::from(image.height()) {
        image.put_pixel(x as u32, y as u32, Rgb(colour));
    }
}

/// The pixels whose centres lie within `radius` of `centre` (dataset pixel coordinates:
/// pixel (i, j) covers [i, i + 1) × [j, j + 1)).
fn disc(image: &mut RgbImage, [cx, cy]: [f64; 2], radius: f64, colour: [u8; 3]) {
    let (x0, x1) = ((cx - radius).floor() as i64, (cx + radius).ceil() as i64);
    let (y0, y1) = ((cy - radius).floor() as i64, (cy + radius).ceil() as i64);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
            if dx * dx + dy * dy <= radius * radius {
                put(image, x, y, colour);
            }
        }
    }
}

/// A one-pixel line: the pixels under evenly spaced points, one per pixel of length.
fn line(image: &mut RgbImage, [ax, ay]: [f64; 2], [bx, by]: [f64; 2], colour: [u8; 3]) {
    let steps = (bx - ax).abs().max((by - ay).abs()).ceil().clamp(1.0, 1e4) as usize;
    for i in 0..=steps {
        let t = i as f64 / steps as f64;
        put(image, (ax + t * (bx - ax)).floor() as i64, (ay + t * (by - ay)).floor() as i64, colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_disc_covers_the_pixels_around_its_centre() {
        let mut image = RgbImage::new(5, 5);
        disc(&mut image, [2.5, 2.5], 1.0, [255, 0, 0]);
        let lit: Vec<(u32, u32)> = image.enumerate_pixels().filter(|(_, _, p)| p.0[0] == 255).map(|(x, y, _)| (x, y)).collect();
        assert_eq!(lit, [(2, 1), (1, 2), (2, 2), (3, 2), (2, 3)]);
        // Off-image parts are clipped.
        disc(&mut image, [0.0, 0.0], 2.0, [0, 255, 0]);
        line(&mut image, [-3.0, 4.5], [9.0, 4.5], [0, 0, 255]);
        assert!((0..5).all(|x| image.get_pixel(x, 4).0 == [0, 0, 255]));
    }

    #[test]
    fn every_bone_runs_toward_the_wrist() {
        for (k, &parent) in KEYPOINT_PARENT.iter().enumerate().skip(1) {
            assert!(parent < k && (parent == 0 || (k - 1) % 4 != 0), "keypoint {k} → {parent}");
        }
    }
}
