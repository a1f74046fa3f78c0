//! Encoders and decoders for member payloads: `.npy` arrays (crate `npyz`), PNG/JPEG
//! (crate `image`), OpenEXR depth (crate `exr`) and JSON labels (`serde_json`).
//!
//! Every decoder checks what the format promises (dtype, shape, C order, finite values,
//! pixel type, mask values), so the same functions serve readers and `verify`. Every
//! encoder checks the same before writing and is deterministic: the same input gives the
//! same bytes (EXR is written single-threaded in increasing line order for that reason).

use std::io::Cursor;

use image::{GrayImage, ImageEncoder, RgbImage};
use npyz::WriterBuilder;
use serde::{de::DeserializeOwned, Serialize};

use crate::error::{Error, ErrorKind};
use crate::member::RgbFormat;

/// Hands per sample; index 0 is the left hand, 1 the right.
pub const HANDS: usize = 2;
/// Vertices of one hand mesh of synthgen's default hands (the MakeHuman-derived hand with
/// forearm), and of every dataset before spec version 4; a dataset's own count is its
/// templates' ([`crate::TemplateFiles::vertices_per_hand`]).
pub const DEFAULT_VERTS_PER_HAND: usize = 4023;
/// Keypoints of one hand (wrist + 4 per finger).
pub const JOINTS_PER_HAND: usize = 21;
/// JPEG quality used by [`encode_rgb`] for [`RgbFormat::Jpeg`].
pub const JPEG_QUALITY: u8 = 95;
/// The only dtype of float arrays: little-endian float32.
pub const F32_DTYPE: &str = "<f4";
/// The only dtype of index arrays: little-endian int32 (what PyTorch indexes with cheaply).
pub const I32_DTYPE: &str = "<i4";

/// Per-hand 3D points, `[left, right]`, each a list of `(x, y, z)` in metres.
/// Stored as one float32 `.npy` array of shape `[2, n, 3]`.
pub type HandPoints = [Vec<[f32; 3]>; HANDS];

/// Per-hand triangles, `[left, right]`, each a list of vertex indices into that hand's
/// vertices. Stored as one int32 `.npy` array of shape `[2, F, 3]`.
pub type HandTriangles = [Vec<[u32; 3]>; HANDS];

/// A depth image: `metres[y * width + x]` is the distance along the camera's z axis of the
/// surface seen by pixel (x, y), row 0 at the top; 0 where no surface was hit.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major depth in metres, `width * height` values.
    pub metres: Vec<f32>,
}

impl DepthMap {
    /// Checks the size and that every value is finite and >= 0.
    fn validate(&self) -> Result<(), Error> {
        let expected = self.width as usize * self.height as usize;
        if self.metres.len() != expected {
            return Err(
                ErrorKind::ArrayShape { expected: format!("[{}, {}]", self.height, self.width), found: vec![self.metres.len() as u64] }.into()
            );
        }
        let bad = self.metres.iter().position(|d| !(d.is_finite() && *d >= 0.0));
        match bad {
            Some(i) => {
                Err(ErrorKind::DepthValue { x: (i % self.width as usize) as u32, y: (i / self.width as usize) as u32, value: self.metres[i] }.into())
            }
            None => Ok(()),
        }
    }
}

fn shape_text(shape: &[Option<u64>]) -> String {
    let dims: Vec<String> = shape.iter().map(|d| d.map_or("*".to_owned(), |d| d.to_string())).collect();
    format!("[{}]", dims.join(", "))
}

/// Reads a C-order `.npy` array of exactly `dtype` whose shape matches `shape` (`None` =
/// any length), returning its shape and flat data. Trailing bytes after the data are an
/// error: a damaged length field must not pass as a valid array.
fn read_npy<T: npyz::Deserialize>(bytes: &[u8], dtype: &'static str, shape: &[Option<u64>]) -> Result<(Vec<u64>, Vec<T>), Error> {
    let mut rest = bytes;
    let npy = npyz::NpyFile::new(&mut rest).map_err(ErrorKind::Npy)?;
    let found_dtype = match npy.dtype() {
        npyz::DType::Plain(type_str) => type_str.to_string(),
        other => other.descr(),
    };
    if found_dtype != dtype {
        return Err(ErrorKind::ArrayDtype { expected: dtype, found: found_dtype }.into());
    }
    let found_shape = npy.shape().to_vec();
    let shape_ok = found_shape.len() == shape.len() && found_shape.iter().zip(shape).all(|(f, e)| e.is_none_or(|e| e == *f));
    if !shape_ok {
        return Err(ErrorKind::ArrayShape { expected: shape_text(shape), found: found_shape }.into());
    }
    if npy.order() != npyz::Order::C {
        return Err(ErrorKind::ArrayOrder.into());
    }
    let data = npy.into_vec::<T>().map_err(ErrorKind::Npy)?;
    if !rest.is_empty() {
        let detail = format!("{} bytes after the array data", rest.len());
        return Err(ErrorKind::Npy(std::io::Error::new(std::io::ErrorKind::InvalidData, detail)).into());
    }
    Ok((found_shape, data))
}

fn write_npy<T: npyz::AutoSerialize + Copy>(shape: &[u64], data: impl IntoIterator<Item = T>) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    let mut writer = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut out).begin_nd().map_err(ErrorKind::Npy)?;
    writer.extend(data).map_err(ErrorKind::Npy)?;
    writer.finish().map_err(ErrorKind::Npy)?;
    Ok(out)
}

fn check_finite(values: &[f32]) -> Result<(), Error> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(ErrorKind::NonFinite { index, value: values[index] }.into()),
        None => Ok(()),
    }
}

/// Encodes per-hand points as float32 `[2, per_hand, 3]`; errors when a hand has another
/// count or a coordinate is not finite.
pub fn encode_points(points: &HandPoints, per_hand: usize) -> Result<Vec<u8>, Error> {
    for hand in points {
        if hand.len() != per_hand {
            return Err(
                ErrorKind::ArrayShape { expected: format!("[{HANDS}, {per_hand}, 3]"), found: vec![HANDS as u64, hand.len() as u64, 3] }.into()
            );
        }
    }
    let flat: Vec<f32> = points.iter().flatten().flatten().copied().collect();
    check_finite(&flat)?;
    write_npy(&[HANDS as u64, per_hand as u64, 3], flat)
}

/// Decodes float32 `[2, n, 3]` points, checking dtype, shape (`n = per_hand` where given),
/// order and finiteness.
pub fn decode_points(bytes: &[u8], per_hand: Option<usize>) -> Result<HandPoints, Error> {
    let (shape, flat) = read_npy::<f32>(bytes, F32_DTYPE, &[Some(HANDS as u64), per_hand.map(|n| n as u64), Some(3)])?;
    check_finite(&flat)?;
    let per_hand = shape[1] as usize;
    let mut hands = flat.chunks_exact(3).map(|p| [p[0], p[1], p[2]]);
    Ok([hands.by_ref().take(per_hand).collect(), hands.collect()])
}

/// Encodes per-hand triangles as int32 `[2, F, 3]`; both hands need the same count `F`,
/// and every index must be below `vertices_per_hand`.
pub fn encode_triangles(triangles: &HandTriangles, vertices_per_hand: usize) -> Result<Vec<u8>, Error> {
    let [left, right] = triangles;
    if left.len() != right.len() {
        return Err(ErrorKind::TemplateFaces { left: left.len(), right: right.len() }.into());
    }
    let flat: Vec<u32> = triangles.iter().flatten().flatten().copied().collect();
    check_indices(flat.iter().map(|&i| i64::from(i)), vertices_per_hand)?;
    // Indices below `vertices_per_hand` (a mesh's vertex count) fit in i32.
    write_npy(&[HANDS as u64, left.len() as u64, 3], flat.into_iter().map(|i| i as i32))
}

/// Decodes int32 `[2, F, 3]` triangles, checking every index is in `0..vertices_per_hand`.
pub fn decode_triangles(bytes: &[u8], vertices_per_hand: usize) -> Result<HandTriangles, Error> {
    let (shape, flat) = read_npy::<i32>(bytes, I32_DTYPE, &[Some(HANDS as u64), None, Some(3)])?;
    check_indices(flat.iter().map(|&i| i64::from(i)), vertices_per_hand)?;
    let per_hand = shape[1] as usize;
    let mut tris = flat.chunks_exact(3).map(|t| [t[0] as u32, t[1] as u32, t[2] as u32]);
    Ok([tris.by_ref().take(per_hand).collect(), tris.collect()])
}

fn check_indices(indices: impl Iterator<Item = i64>, bound: usize) -> Result<(), Error> {
    for (index, value) in indices.enumerate() {
        if value < 0 || value >= bound as i64 {
            return Err(ErrorKind::IndexOutOfRange { index, value, bound }.into());
        }
    }
    Ok(())
}

fn image_format(format: RgbFormat) -> image::ImageFormat {
    match format {
        RgbFormat::Png => image::ImageFormat::Png,
        RgbFormat::Jpeg => image::ImageFormat::Jpeg,
    }
}

fn encode_png(raw: &[u8], width: u32, height: u32, color: image::ExtendedColorType) -> Result<Vec<u8>, Error> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out).write_image(raw, width, height, color).map_err(ErrorKind::Image)?;
    Ok(out)
}

/// Encodes an RGB image as PNG or as JPEG of quality [`JPEG_QUALITY`].
pub fn encode_rgb(image: &RgbImage, format: RgbFormat) -> Result<Vec<u8>, Error> {
    encode_camera_image(image.as_raw(), image.dimensions(), image::ExtendedColorType::Rgb8, format)
}

/// Encodes a monochrome camera's greyscale image like [`encode_rgb`], in one channel.
pub fn encode_grey(image: &GrayImage, format: RgbFormat) -> Result<Vec<u8>, Error> {
    encode_camera_image(image.as_raw(), image.dimensions(), image::ExtendedColorType::L8, format)
}

fn encode_camera_image(raw: &[u8], (width, height): (u32, u32), color: image::ExtendedColorType, format: RgbFormat) -> Result<Vec<u8>, Error> {
    match format {
        RgbFormat::Png => encode_png(raw, width, height, color),
        RgbFormat::Jpeg => {
            let mut out = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, JPEG_QUALITY)
                .write_image(raw, width, height, color)
                .map_err(ErrorKind::Image)?;
            Ok(out)
        }
    }
}

fn decode_image(bytes: &[u8], format: image::ImageFormat) -> Result<image::DynamicImage, Error> {
    Ok(image::load_from_memory_with_format(bytes, format).map_err(ErrorKind::Image)?)
}

fn wrong_pixel_type(expected: &'static str, found: &image::DynamicImage) -> Error {
    ErrorKind::ImageType { expected, found: format!("{:?}", found.color()) }.into()
}

/// Decodes a camera image; it must be 8-bit RGB without alpha, or a monochrome camera's
/// 8-bit grey, which comes back with three equal channels.
pub fn decode_rgb(bytes: &[u8], format: RgbFormat) -> Result<RgbImage, Error> {
    match decode_image(bytes, image_format(format))? {
        image::DynamicImage::ImageRgb8(image) => Ok(image),
        grey @ image::DynamicImage::ImageLuma8(_) => Ok(grey.to_rgb8()),
        other => Err(wrong_pixel_type("Rgb8 or L8", &other)),
    }
}

/// The largest value of an instance mask: 5, the torso (SPEC.md).
pub const MASK_MAX: u8 = 5;

fn check_mask_values(mask: &GrayImage) -> Result<(), Error> {
    match mask.enumerate_pixels().find(|(_, _, p)| p.0[0] > MASK_MAX) {
        Some((x, y, p)) => Err(ErrorKind::MaskValue { x, y, value: p.0[0] }.into()),
        None => Ok(()),
    }
}

/// Encodes an instance mask (0 background, 1 left hand, 2 right hand, 3 left arm, 4 right
/// arm, 5 torso) as 8-bit grey PNG.
pub fn encode_mask(mask: &GrayImage) -> Result<Vec<u8>, Error> {
    check_mask_values(mask)?;
    let (width, height) = mask.dimensions();
    encode_png(mask.as_raw(), width, height, image::ExtendedColorType::L8)
}

/// Decodes an instance mask; it must be 8-bit grey PNG with values 0 to [`MASK_MAX`].
pub fn decode_mask(bytes: &[u8]) -> Result<GrayImage, Error> {
    match decode_image(bytes, image::ImageFormat::Png)? {
        image::DynamicImage::ImageLuma8(mask) => {
            check_mask_values(&mask)?;
            Ok(mask)
        }
        other => Err(wrong_pixel_type("L8", &other)),
    }
}

/// The one channel of a depth EXR.
const DEPTH_CHANNEL: &str = "Z";

/// Encodes depth as a single-part scanline OpenEXR with one float32 channel `Z`, ZIP
/// compressed (lossless), written in increasing line order so the bytes are reproducible.
pub fn encode_depth(depth: &DepthMap) -> Result<Vec<u8>, Error> {
    use exr::prelude::*;
    depth.validate()?;
    let channel = AnyChannel::new(DEPTH_CHANNEL, FlatSamples::F32(depth.metres.clone()));
    let layer = Layer::new(
        (depth.width as usize, depth.height as usize),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(vec![channel])),
    );
    let mut out = Cursor::new(Vec::new());
    Image::from_layer(layer).write().non_parallel().to_buffered(&mut out).map_err(ErrorKind::Exr)?;
    Ok(out.into_inner())
}

/// Decodes a depth EXR: one float32 channel `Z`, finite values >= 0.
pub fn decode_depth(bytes: &[u8]) -> Result<DepthMap, Error> {
    let (name, depth) = decode_single_channel(bytes)?;
    if name != DEPTH_CHANNEL {
        return Err(ErrorKind::DepthChannels { found: vec![name] }.into());
    }
    depth.validate()?;
    Ok(depth)
}

/// The one float32 channel of an EXR and its name, unchecked: what a renderer writes before
/// it becomes a dataset's depth (Blender names a black-and-white channel after itself, not `Z`).
pub fn decode_single_channel(bytes: &[u8]) -> Result<(String, DepthMap), Error> {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(ErrorKind::Exr)?;
    let layer = image.layer_data;
    let channels = layer.channel_data.list;
    let names = || channels.iter().map(|c| c.name.to_string()).collect::<Vec<_>>();
    let (name, metres) = match channels.as_slice() {
        [channel] => match &channel.sample_data {
            FlatSamples::F32(values) => (channel.name.to_string(), values.clone()),
            _ => return Err(ErrorKind::DepthChannels { found: names() }.into()),
        },
        _ => return Err(ErrorKind::DepthChannels { found: names() }.into()),
    };
    Ok((name, DepthMap { width: layer.size.width() as u32, height: layer.size.height() as u32, metres }))
}

/// Serialises labels as compact JSON; they must serialise to a JSON object.
pub fn encode_labels<T: Serialize + ?Sized>(labels: &T) -> Result<Vec<u8>, Error> {
    let bytes = serde_json::to_vec(labels).map_err(ErrorKind::Json)?;
    if bytes.first() != Some(&b'{') {
        let value: serde_json::Value = serde_json::from_slice(&bytes).map_err(ErrorKind::Json)?;
        return Err(ErrorKind::LabelsNotObject { found: json_type(&value) }.into());
    }
    Ok(bytes)
}

/// Parses labels into `T` (a typed struct or `serde_json::Value`); the JSON must be an object.
pub fn decode_labels<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, Error> {
    let value: serde_json::Value = serde_json::from_slice(bytes).map_err(ErrorKind::Json)?;
    if !value.is_object() {
        return Err(ErrorKind::LabelsNotObject { found: json_type(&value) }.into());
    }
    Ok(serde_json::from_value(value).map_err(ErrorKind::Json)?)
}

fn json_type(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "boolean",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "array",
        serde_json::Value::Object(_) => "object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(per_hand: usize) -> HandPoints {
        let hand = |h: usize| (0..per_hand).map(|i| [i as f32 * 0.001, h as f32, -0.5]).collect();
        [hand(0), hand(1)]
    }

    #[test]
    fn points_round_trip_hand_major() {
        let p = points(JOINTS_PER_HAND);
        let bytes = encode_points(&p, JOINTS_PER_HAND).unwrap();
        assert_eq!(decode_points(&bytes, Some(JOINTS_PER_HAND)).unwrap(), p);
        // numpy's header is text; the data is flat C order: hand, point, coordinate.
        let data_start = bytes.len() - 2 * 21 * 3 * 4;
        let header = String::from_utf8_lossy(&bytes[..data_start]);
        assert!(header.contains("'descr': '<f4'") && header.contains("'shape': (2, 21, 3"), "{header}");
        let float_at = |i: usize| f32::from_le_bytes(bytes[data_start + 4 * i..][..4].try_into().unwrap());
        assert_eq!(float_at(21 * 3 + 5 * 3 + 1), p[1][5][1]);
    }

    #[test]
    fn wrong_shape_dtype_and_non_finite_are_caught() {
        let bytes = encode_points(&points(20), 20).unwrap();
        assert!(matches!(decode_points(&bytes, Some(21)).unwrap_err().kind, ErrorKind::ArrayShape { .. }));
        let ints = write_npy(&[2, 21, 3], std::iter::repeat_n(1i32, 126)).unwrap();
        assert!(matches!(decode_points(&ints, Some(21)).unwrap_err().kind, ErrorKind::ArrayDtype { .. }));
        let mut p = points(21);
        p[1][3][2] = f32::NAN;
        assert!(matches!(encode_points(&p, 21).unwrap_err().kind, ErrorKind::NonFinite { index: 74, .. }));
        let nan = write_npy(&[2, 21, 3], p.iter().flatten().flatten().copied()).unwrap();
        assert!(matches!(decode_points(&nan, Some(21)).unwrap_err().kind, ErrorKind::NonFinite { index: 74, .. }));
        let mut long = bytes.clone();
        long.extend_from_slice(&[0; 4]);
        assert!(matches!(decode_points(&long, Some(20)).unwrap_err().kind, ErrorKind::Npy(_)));
        assert!(decode_points(&bytes[..bytes.len() - 1], Some(20)).is_err());
    }

    #[test]
    fn triangles_round_trip_and_check_bounds() {
        let tris: HandTriangles = [vec![[0, 1, 2], [2, 1, 3]], vec![[0, 2, 1], [2, 3, 1]]];
        let bytes = encode_triangles(&tris, 4).unwrap();
        assert_eq!(decode_triangles(&bytes, 4).unwrap(), tris);
        assert!(matches!(decode_triangles(&bytes, 3).unwrap_err().kind, ErrorKind::IndexOutOfRange { value: 3, .. }));
        let uneven: HandTriangles = [vec![[0, 1, 2]], vec![]];
        assert!(matches!(encode_triangles(&uneven, 4).unwrap_err().kind, ErrorKind::TemplateFaces { .. }));
    }

    #[test]
    fn images_round_trip() {
        let rgb = RgbImage::from_fn(17, 9, |x, y| image::Rgb([x as u8 * 10, y as u8 * 20, 7]));
        let png = encode_rgb(&rgb, RgbFormat::Png).unwrap();
        assert_eq!(decode_rgb(&png, RgbFormat::Png).unwrap(), rgb);
        let jpg = encode_rgb(&rgb, RgbFormat::Jpeg).unwrap();
        assert_eq!(decode_rgb(&jpg, RgbFormat::Jpeg).unwrap().dimensions(), (17, 9));
        assert!(decode_rgb(&png, RgbFormat::Jpeg).is_err());
        let grey = GrayImage::from_fn(17, 9, |x, y| image::Luma([x as u8 * 10 + y as u8]));
        let grey_png = encode_grey(&grey, RgbFormat::Png).unwrap();
        assert_eq!(decode_rgb(&grey_png, RgbFormat::Png).unwrap(), image::DynamicImage::ImageLuma8(grey.clone()).to_rgb8());
        assert_eq!(decode_rgb(&encode_grey(&grey, RgbFormat::Jpeg).unwrap(), RgbFormat::Jpeg).unwrap().dimensions(), (17, 9));

        let mask = GrayImage::from_fn(6, 4, |x, _| image::Luma([x as u8]));
        assert_eq!(decode_mask(&encode_mask(&mask).unwrap()).unwrap(), mask);
        assert!(matches!(decode_mask(&png).unwrap_err().kind, ErrorKind::ImageType { .. }));
        let bad = GrayImage::from_pixel(2, 2, image::Luma([MASK_MAX + 1]));
        assert!(matches!(encode_mask(&bad).unwrap_err().kind, ErrorKind::MaskValue { value: 6, .. }));
        let bad_png = encode_png(bad.as_raw(), 2, 2, image::ExtendedColorType::L8).unwrap();
        assert!(matches!(decode_mask(&bad_png).unwrap_err().kind, ErrorKind::MaskValue { .. }));
    }

    #[test]
    fn depth_round_trips_exactly_and_deterministically() {
        let depth = DepthMap { width: 7, height: 5, metres: (0..35).map(|i| if i % 4 == 0 { 0.0 } else { 0.25 + i as f32 * 0.01 }).collect() };
        let bytes = encode_depth(&depth).unwrap();
        assert_eq!(decode_depth(&bytes).unwrap(), depth);
        assert_eq!(encode_depth(&depth).unwrap(), bytes);
        let mut bad = depth.clone();
        bad.metres[8] = -1.0;
        assert!(matches!(encode_depth(&bad).unwrap_err().kind, ErrorKind::DepthValue { x: 1, y: 1, .. }));
        assert!(decode_depth(&bytes[..bytes.len() / 2]).is_err());
    }

    #[test]
    fn labels_must_be_objects() {
        let value = serde_json::json!({"b": 1, "a": [1.5, 2]});
        let bytes = encode_labels(&value).unwrap();
        assert_eq!(decode_labels::<serde_json::Value>(&bytes).unwrap(), value);
        assert!(matches!(encode_labels(&[1, 2]).unwrap_err().kind, ErrorKind::LabelsNotObject { found: "array" }));
        assert!(matches!(decode_labels::<serde_json::Value>(b"3").unwrap_err().kind, ErrorKind::LabelsNotObject { .. }));
        assert!(decode_labels::<serde_json::Value>(b"{").is_err());
    }
}
