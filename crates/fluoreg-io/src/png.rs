//! PNG in and out through the `png` crate: 8 and 16-bit greyscale read, 8-bit grey, RGB and
//! 16-bit grey written.

use std::io::BufReader;
use std::path::Path;

use fluoreg::Image2;
use fluoreg::{quantile_window, window_to_u8};
use png::{BitDepth, ColorType, Transformations};

use crate::{atomic_write, IoError};

/// Encode `bytes` (rows top to bottom, big-endian samples for 16 bits) as one PNG, atomically,
/// with `text` as tEXt chunks (keyword, text) before the pixels.
fn write_png(
    path: &Path,
    (width, height): (usize, usize),
    (colour, depth): (ColorType, BitDepth),
    bytes: &[u8],
    text: &[(&str, String)],
) -> Result<(), IoError> {
    let (w, h) = (
        u32::try_from(width).map_err(|_| too_large(path))?,
        u32::try_from(height).map_err(|_| too_large(path))?,
    );
    atomic_write(path, |out| {
        let mut encoder = png::Encoder::new(out, w, h);
        encoder.set_color(colour);
        encoder.set_depth(depth);
        for (keyword, value) in text {
            encoder
                .add_text_chunk((*keyword).to_string(), value.clone())
                .map_err(std::io::Error::other)?;
        }
        let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
        writer
            .write_image_data(bytes)
            .map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    })
}

fn too_large(path: &Path) -> IoError {
    IoError::Encode {
        path: path.to_path_buf(),
        message: "image too large for PNG".into(),
    }
}

/// Read an 8 or 16-bit greyscale PNG (bit depths below 8 expanded to 8) as float pixel values,
/// and the intensity model its tEXt chunk [`crate::INTENSITY_KEYWORD`] states, if any;
/// colour, grey with alpha and palette images are refused. The header's size is checked
/// against the limits before anything is decoded.
pub(crate) fn read_png(
    path: &Path,
) -> Result<(Image2<f32>, Option<crate::StatedIntensity>), IoError> {
    crate::limits::regular_file(path)?;
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut decoder = png::Decoder::new(BufReader::new(file));
    decoder.set_transformations(Transformations::EXPAND);
    // The decoder's own allocations (pixels, text chunks) within the process's byte limit.
    let max_bytes = fluoreg::Limits::current().max_bytes;
    decoder.set_limits(png::Limits {
        bytes: usize::try_from(max_bytes).unwrap_or(usize::MAX),
    });
    let header =
        |e: png::DecodingError| IoError::format(path, format!("PNG: cannot read the header: {e}"));
    let mut reader = decoder.read_info().map_err(header)?;
    let info = reader.info();
    let (w, h) = (info.width as usize, info.height as usize);
    let stated = info
        .uncompressed_latin1_text
        .iter()
        .find(|t| t.keyword == crate::INTENSITY_KEYWORD)
        .map(|t| {
            crate::formats::stated_intensity(
                path,
                &format!("tEXt {}", crate::INTENSITY_KEYWORD),
                &t.text,
            )
        })
        .transpose()?;
    crate::limits::image_size(path, "IHDR width x height", &[w, h], 4)?;
    // What the decoder gives after expansion: a transparency chunk would add an alpha channel.
    let (colour, depth) = reader.output_color_type();
    if colour != ColorType::Grayscale {
        return Err(IoError::format(
            path,
            format!("colour type: expected 8 or 16-bit greyscale, got {colour:?}"),
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| IoError::format(path, "PNG: image too large"))?;
    let mut bytes = Vec::new();
    crate::limits::reserve(path, &mut bytes, size, "PNG pixels")?;
    bytes.resize(size, 0u8);
    reader
        .next_frame(&mut bytes)
        .map_err(|e| IoError::format(path, format!("PNG: cannot decode: {e}")))?;
    let data: Vec<f32> = if depth == BitDepth::Sixteen {
        bytes
            .chunks_exact(2)
            .map(|b| f32::from(u16::from_be_bytes([b[0], b[1]])))
            .collect()
    } else {
        bytes.into_iter().map(f32::from).collect()
    };
    let image = Image2::new(w, h, data).map_err(|e| IoError::format(path, e.to_string()))?;
    Ok((image, stated))
}

/// Write an 8-bit grey image as PNG, atomically.
pub fn write_png_gray(path: &Path, image: &Image2<u8>) -> Result<(), IoError> {
    write_png(
        path,
        (image.width, image.height),
        (ColorType::Grayscale, BitDepth::Eight),
        &image.data,
        &[],
    )
}

/// Write an 8-bit RGB image as PNG, atomically.
pub fn write_png_rgb(path: &Path, image: &Image2<[u8; 3]>) -> Result<(), IoError> {
    let bytes: Vec<u8> = image.data.iter().flatten().copied().collect();
    write_png(
        path,
        (image.width, image.height),
        (ColorType::Rgb, BitDepth::Eight),
        &bytes,
        &[],
    )
}

/// Write RGB frames of one size as an animated PNG (APNG; a viewer without APNG shows the
/// first frame), each shown `delay_ms` milliseconds, looping, atomically.
pub fn write_apng_rgb(
    path: &Path,
    frames: &[Image2<[u8; 3]>],
    delay_ms: u16,
) -> Result<(), IoError> {
    let Some(first) = frames.first() else {
        return Err(IoError::Encode {
            path: path.to_path_buf(),
            message: "an animation needs at least one frame".into(),
        });
    };
    if frames
        .iter()
        .any(|f| (f.width, f.height) != (first.width, first.height))
    {
        return Err(IoError::Encode {
            path: path.to_path_buf(),
            message: "animation frames of different sizes".into(),
        });
    }
    let (w, h) = (
        u32::try_from(first.width).map_err(|_| too_large(path))?,
        u32::try_from(first.height).map_err(|_| too_large(path))?,
    );
    let count = u32::try_from(frames.len()).map_err(|_| too_large(path))?;
    atomic_write(path, |out| {
        let other = std::io::Error::other;
        let mut encoder = png::Encoder::new(out, w, h);
        encoder.set_color(ColorType::Rgb);
        encoder.set_depth(BitDepth::Eight);
        encoder.set_animated(count, 0).map_err(other)?;
        encoder.set_frame_delay(delay_ms, 1000).map_err(other)?;
        let mut writer = encoder.write_header().map_err(other)?;
        for frame in frames {
            let bytes: Vec<u8> = frame.data.iter().flatten().copied().collect();
            writer.write_image_data(&bytes).map_err(other)?;
        }
        writer.finish().map_err(other)
    })
}

/// Write a float image (a DRR, an X-ray) as an 8-bit PNG preview, windowed to its 1st..99th
/// percentile so that a few extreme pixels do not wash it out. For viewing, not for analysis.
pub fn write_preview_png(path: &Path, image: &Image2<f32>) -> Result<(), IoError> {
    let (lo, hi) = quantile_window(image, 0.01, 0.99);
    write_png_gray(path, &window_to_u8(image, lo, hi))
}

/// Write a 16-bit greyscale PNG of `image` windowed linearly from `lo` (0) to `hi` (65535),
/// atomically, stating `intensity` in its tEXt chunk [`crate::INTENSITY_KEYWORD`] when given
/// (the window is an increasing affine map: the model holds for the stored values too).
pub fn write_png16(
    path: &Path,
    image: &Image2<f32>,
    (lo, hi): (f32, f32),
    intensity: Option<fluoreg::IntensityModel>,
) -> Result<(), IoError> {
    let scale = if hi > lo { 65535.0 / (hi - lo) } else { 0.0 };
    let bytes: Vec<u8> = image
        .data
        .iter()
        .flat_map(|&v| (((v - lo) * scale).round().clamp(0.0, 65535.0) as u16).to_be_bytes())
        .collect();
    write_png(
        path,
        (image.width, image.height),
        (ColorType::Grayscale, BitDepth::Sixteen),
        &bytes,
        &intensity
            .map(|m| (crate::INTENSITY_KEYWORD, m.to_string()))
            .into_iter()
            .collect::<Vec<_>>(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_through_a_decoder() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.png");
        let img = Image2::new(3, 2, vec![0u8, 50, 100, 150, 200, 250]).unwrap();
        write_png_gray(&path, &img).unwrap();
        let (back, stated) = read_png(&path).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(stated, None);
        let expected: Vec<f32> = img.data.iter().map(|&b| f32::from(b)).collect();
        assert_eq!(back.data, expected);
        let rgb = Image2::new(2, 1, vec![[255u8, 0, 0], [0, 0, 255]]).unwrap();
        let path = dir.path().join("c.png");
        write_png_rgb(&path, &rgb).unwrap();
        let mut reader = png::Decoder::new(BufReader::new(std::fs::File::open(&path).unwrap()))
            .read_info()
            .unwrap();
        let mut bytes = vec![0u8; reader.output_buffer_size().unwrap()];
        reader.next_frame(&mut bytes).unwrap();
        assert_eq!(reader.info().color_type, ColorType::Rgb);
        assert_eq!(bytes, vec![255, 0, 0, 0, 0, 255]);
    }

    #[test]
    fn low_bit_depths_are_expanded_and_palettes_refused() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, colour: ColorType, depth: BitDepth, bytes: &[u8]| {
            let path = dir.path().join(name);
            let mut encoder = png::Encoder::new(std::fs::File::create(&path).unwrap(), 8, 1);
            encoder.set_color(colour);
            encoder.set_depth(depth);
            if colour == ColorType::Indexed {
                encoder.set_palette(vec![0u8, 0, 0, 255, 255, 255]);
            }
            let mut w = encoder.write_header().unwrap();
            w.write_image_data(bytes).unwrap();
            w.finish().unwrap();
            path
        };
        // One row of 8 one-bit pixels: 1010 0001.
        let bits = write(
            "bits.png",
            ColorType::Grayscale,
            BitDepth::One,
            &[0b1010_0001],
        );
        let (back, _) = read_png(&bits).unwrap();
        assert_eq!(
            back.data,
            vec![255.0, 0.0, 255.0, 0.0, 0.0, 0.0, 0.0, 255.0]
        );
        let palette = write("pal.png", ColorType::Indexed, BitDepth::One, &[0b1010_0001]);
        let e = read_png(&palette).unwrap_err().to_string();
        assert!(e.contains("pal.png") && e.contains("greyscale"), "{e}");
    }
}
