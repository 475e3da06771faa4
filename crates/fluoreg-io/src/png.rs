//! PNG output (8-bit grey and RGB) through the `image` crate.

use std::path::Path;

use fluoreg::Image2;
use fluoreg::{quantile_window, window_to_u8};
use image::{ExtendedColorType, ImageEncoder};

use crate::{atomic_write, IoError};

fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    bytes: &[u8],
    colour: ExtendedColorType,
) -> Result<(), IoError> {
    let (w, h) = (
        u32::try_from(width).map_err(|_| too_large(path))?,
        u32::try_from(height).map_err(|_| too_large(path))?,
    );
    atomic_write(path, |out| {
        image::codecs::png::PngEncoder::new(out)
            .write_image(bytes, w, h, colour)
            .map_err(std::io::Error::other)
    })
}

fn too_large(path: &Path) -> IoError {
    IoError::Encode {
        path: path.to_path_buf(),
        message: "image too large for PNG".into(),
    }
}

/// Write an 8-bit grey image as PNG, atomically.
pub fn write_png_gray(path: &Path, image: &Image2<u8>) -> Result<(), IoError> {
    write_png(
        path,
        image.width,
        image.height,
        &image.data,
        ExtendedColorType::L8,
    )
}

/// Write an 8-bit RGB image as PNG, atomically.
pub fn write_png_rgb(path: &Path, image: &Image2<[u8; 3]>) -> Result<(), IoError> {
    let bytes: Vec<u8> = image.data.iter().flatten().copied().collect();
    write_png(
        path,
        image.width,
        image.height,
        &bytes,
        ExtendedColorType::Rgb8,
    )
}

/// Write a float image (a DRR, an X-ray) as an 8-bit PNG preview, windowed to its 1st..99th
/// percentile so that a few extreme pixels do not wash it out. For viewing, not for analysis.
pub fn write_preview_png(path: &Path, image: &Image2<f32>) -> Result<(), IoError> {
    let (lo, hi) = quantile_window(image, 0.01, 0.99);
    write_png_gray(path, &window_to_u8(image, lo, hi))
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
        let back = image::open(&path).unwrap().to_luma8();
        assert_eq!(back.dimensions(), (3, 2));
        assert_eq!(back.into_raw(), img.data);
        let rgb = Image2::new(2, 1, vec![[255u8, 0, 0], [0, 0, 255]]).unwrap();
        let path = dir.path().join("c.png");
        write_png_rgb(&path, &rgb).unwrap();
        assert_eq!(
            image::open(&path).unwrap().to_rgb8().into_raw(),
            vec![255, 0, 0, 0, 0, 255]
        );
    }
}
