//! One entry point per kind of file: [`read_volume`] and [`read_image`] pick the format from
//! the path (a folder is a DICOM series; otherwise the extension, and the DICOM preamble for
//! files without one), TIFF and PNG images are read and written here.

use std::path::Path;

use fluoreg::{Image2, Volume};

use crate::{atomic_write, IoError};

/// The volume formats fluoreg reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VolumeFormat {
    /// NIfTI-1 or NIfTI-2, `.nii` / `.nii.gz`.
    Nifti,
    /// MetaImage, `.mha` / `.mhd`.
    MetaImage,
    /// NRRD, `.nrrd` / `.nhdr`.
    Nrrd,
    /// A folder of DICOM files.
    DicomSeries,
}

/// The format of a volume path, or an error saying which names are known.
pub fn volume_format(path: &Path) -> Result<VolumeFormat, IoError> {
    if path.is_dir() {
        return Ok(VolumeFormat::DicomSeries);
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        Ok(VolumeFormat::Nifti)
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        Ok(VolumeFormat::MetaImage)
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        Ok(VolumeFormat::Nrrd)
    } else if !path.exists() {
        Err(IoError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        ))
    } else {
        Err(IoError::format(
            path,
            "volume format: expected a .nii, .nii.gz, .mha, .mhd, .nrrd or .nhdr file, or a \
             folder of DICOM files",
        ))
    }
}

/// Read a volume of any supported format, in the LPS frame, with the values as the file
/// defines them (Hounsfield units for a CT: NIfTI scl_slope/scl_inter, DICOM
/// RescaleSlope/Intercept applied). `series_uid` picks one series of a DICOM folder (an error
/// for the other formats).
pub fn read_volume(path: &Path, series_uid: Option<&str>) -> Result<Volume<f32>, IoError> {
    Ok(read_volume_and_position(path, series_uid)?.0)
}

/// [`read_volume`], and the PatientPosition (0018,5100) a DICOM series states (`None` for
/// the other formats, which do not record it).
pub fn read_volume_and_position(
    path: &Path,
    series_uid: Option<&str>,
) -> Result<(Volume<f32>, Option<String>), IoError> {
    let format = volume_format(path)?;
    if format != VolumeFormat::DicomSeries {
        crate::limits::regular_file(path)?;
        if let Some(uid) = series_uid {
            // Ignoring it would register another CT than the one the user asked for.
            return Err(IoError::format(
                path,
                format!(
                    "series UID {uid:?} (series_uid, --series-uid): expected a DICOM series \
                     folder to pick it from, got a {format:?} file"
                ),
            ));
        }
    }
    let (volume, position) = match format {
        VolumeFormat::Nifti => (crate::read_nifti(path)?, None),
        VolumeFormat::MetaImage => (crate::read_mha_volume(path)?, None),
        VolumeFormat::Nrrd => (crate::read_nrrd(path)?, None),
        VolumeFormat::DicomSeries => {
            let (volume, info) = crate::read_dicom_series(path, series_uid)?;
            (volume, info.patient_position)
        }
    };
    volume
        .check_finite()
        .map_err(|e| IoError::format(path, e.to_string()))?;
    for (axis, &mm) in volume.grid.spacing_mm.iter().enumerate() {
        fluoreg::check_spacing(&format!("voxel spacing[{axis}]"), mm)
            .map_err(|e| IoError::format(path, e.to_string()))?;
    }
    Ok((volume, position))
}

/// An X-ray image and what its file says about the detector.
#[derive(Clone, Debug, PartialEq)]
pub struct XrayImage {
    /// The pixels; row 0 is the file's first row.
    pub image: Image2<f32>,
    /// `[between columns, between rows]`, mm, when the file records it (DICOM, MetaImage).
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// What the file says its values are, when it says (see [`StatedIntensity`]).
    pub stated_intensity: Option<StatedIntensity>,
}

/// An image file's own statement of its intensity model: a PNG's tEXt chunk
/// [`INTENSITY_KEYWORD`], a TIFF's ImageDescription `fluoreg intensity: MODEL`, a DICOM's
/// PixelIntensityRelationship (0028,1040). fluoreg's writers state it; a file without one gets
/// `fluoreg::detect_intensity_model` when its case file does not say either.
#[derive(Clone, Debug, PartialEq)]
pub struct StatedIntensity {
    /// The model.
    pub model: fluoreg::IntensityModel,
    /// Where and how the file states it, in words.
    pub statement: String,
}

/// The PNG tEXt keyword (and the TIFF ImageDescription's prefix, before `: `) that states an
/// image's intensity model by its name (`line-integral`, `raw`, `processed`).
pub const INTENSITY_KEYWORD: &str = "fluoreg intensity";

/// The model named by `text` in a file's `field`, or an error naming both.
pub(crate) fn stated_intensity(
    path: &Path,
    field: &str,
    text: &str,
) -> Result<StatedIntensity, IoError> {
    let model = text
        .trim()
        .parse::<fluoreg::IntensityModel>()
        .map_err(|_| {
            IoError::format(
                path,
                format!(
                    "{field}: expected line-integral, raw or processed, got {:?}",
                    text.trim()
                ),
            )
        })?;
    Ok(StatedIntensity {
        model,
        statement: format!("the file states it ({field} {model})"),
    })
}

/// The intensity statement of a TIFF's ImageDescription, if it is one.
fn tiff_statement(
    path: &Path,
    description: Option<String>,
) -> Result<Option<StatedIntensity>, IoError> {
    let Some(text) = description else {
        return Ok(None);
    };
    match text.trim_end_matches('\0').split_once(':') {
        Some((key, value)) if key.trim() == INTENSITY_KEYWORD => Ok(Some(stated_intensity(
            path,
            "TIFF ImageDescription fluoreg intensity",
            value,
        )?)),
        _ => Ok(None),
    }
}

/// The ImageDescription text that states `model`.
fn tiff_description(model: fluoreg::IntensityModel) -> String {
    format!("{INTENSITY_KEYWORD}: {model}")
}

/// Read an X-ray image: PNG (8 or 16-bit grey), TIFF (8, 16 or 32-bit grey, float included),
/// DICOM (frame `frame` of CR, DX, XA, RF; MONOCHROME1 inverted, see
/// [`crate::read_dicom_image`]) or 2D MetaImage. Values are as stored otherwise. Colour images
/// and non-finite pixels are refused.
pub fn read_image(path: &Path, frame: u32) -> Result<XrayImage, IoError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let ext = |e: &str| name.ends_with(e);
    crate::limits::regular_file(path)?;
    let (image, stated_intensity) =
        if ext(".dcm") || ext(".dicom") || crate::dicom::has_dicom_marker(path) {
            let d = crate::read_dicom_image(path, frame)?;
            return Ok(XrayImage {
                image: d.image,
                pixel_spacing_mm: d.pixel_spacing_mm,
                stated_intensity: crate::xray_header::read_xray_header(path)
                    .ok()
                    .and_then(|h| h.stated_intensity()),
            });
        } else if ext(".mha") || ext(".mhd") {
            let image = crate::read_mha_image(path)?;
            return Ok(XrayImage {
                image,
                pixel_spacing_mm: crate::mha::image_spacing(path)?,
                stated_intensity: None,
            });
        } else if ext(".tif") || ext(".tiff") {
            read_tiff(path)?
        } else if ext(".png") {
            crate::png::read_png(path)?
        } else {
            return Err(IoError::format(
                path,
                "image format: expected .png, .tif/.tiff, .dcm (or a DICOM file) or .mha/.mhd",
            ));
        };
    if frame != 0 {
        return Err(IoError::format(
            path,
            format!("frame {frame}: this format holds one frame"),
        ));
    }
    if let Some(i) = image.data.iter().position(|v| !v.is_finite()) {
        return Err(IoError::format(
            path,
            format!(
                "pixel ({}, {}): expected a finite value, got {}",
                i % image.width,
                i / image.width,
                image.data[i]
            ),
        ));
    }
    Ok(XrayImage {
        image,
        pixel_spacing_mm: None,
        stated_intensity,
    })
}

fn read_tiff(path: &Path) -> Result<(Image2<f32>, Option<StatedIntensity>), IoError> {
    use tiff::decoder::Decoder;
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut decoder = Decoder::new(std::io::BufReader::new(file))
        .map_err(|e| IoError::format(path, format!("TIFF: cannot read: {e}")))?;
    let stated = tiff_statement(path, description(&mut decoder))?;
    Ok((tiff_page(&mut decoder, path)?, stated))
}

/// The current page's ImageDescription, when it has one in ASCII.
fn description<R: std::io::Read + std::io::Seek>(
    decoder: &mut tiff::decoder::Decoder<R>,
) -> Option<String> {
    decoder
        .get_tag_ascii_string(tiff::tags::Tag::ImageDescription)
        .ok()
}

/// Every page of a TIFF held in `bytes` (read from `path`), their pixels together within the
/// byte limit, and the first page's intensity statement.
pub(crate) fn tiff_pages_of(
    path: &Path,
    bytes: &[u8],
) -> Result<(Vec<Image2<f32>>, Option<StatedIntensity>), IoError> {
    use tiff::decoder::Decoder;
    let mut decoder = Decoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| IoError::format(path, format!("TIFF: cannot read: {e}")))?;
    let stated = tiff_statement(path, description(&mut decoder))?;
    let mut pages = Vec::new();
    let mut pixels = 0usize;
    loop {
        let page = tiff_page(&mut decoder, path)?;
        pixels += page.data.len();
        crate::limits::image_size(path, "pixels of every page", &[pixels, 1], 4)?;
        pages.push(page);
        if !decoder.more_images() {
            return Ok((pages, stated));
        }
        decoder
            .next_image()
            .map_err(|e| IoError::format(path, format!("TIFF page {}: {e}", pages.len())))?;
    }
}

/// Write greyscale float pages into one TIFF, atomically, each page's ImageDescription
/// stating `intensity` (see [`StatedIntensity`]) when given.
pub fn write_tiff_pages(
    path: &Path,
    pages: &[Image2<f32>],
    intensity: Option<fluoreg::IntensityModel>,
) -> Result<(), IoError> {
    atomic_write(path, |out| {
        let mut encoder = tiff::encoder::TiffEncoder::new(out).map_err(std::io::Error::other)?;
        for page in pages {
            write_tiff_page(&mut encoder, page, intensity).map_err(std::io::Error::other)?;
        }
        Ok(())
    })
}

/// One float page, its ImageDescription stating `intensity` when given.
fn write_tiff_page<W: std::io::Write + std::io::Seek>(
    encoder: &mut tiff::encoder::TiffEncoder<W>,
    page: &Image2<f32>,
    intensity: Option<fluoreg::IntensityModel>,
) -> tiff::TiffResult<()> {
    let mut image = encoder.new_image::<tiff::encoder::colortype::Gray32Float>(
        page.width as u32,
        page.height as u32,
    )?;
    if let Some(model) = intensity {
        image.encoder().write_tag(
            tiff::tags::Tag::ImageDescription,
            tiff_description(model).as_str(),
        )?;
    }
    image.write_data(&page.data)
}

/// The decoder's current page as a greyscale image.
fn tiff_page<R: std::io::Read + std::io::Seek>(
    decoder: &mut tiff::decoder::Decoder<R>,
    path: &Path,
) -> Result<Image2<f32>, IoError> {
    use tiff::decoder::DecodingResult;
    let colour = decoder
        .colortype()
        .map_err(|e| IoError::format(path, format!("TIFF: {e}")))?;
    if !matches!(colour, tiff::ColorType::Gray(_)) {
        return Err(IoError::format(
            path,
            format!(
                "PhotometricInterpretation/SamplesPerPixel: expected greyscale, got {colour:?}"
            ),
        ));
    }
    let (w, h) = decoder
        .dimensions()
        .map_err(|e| IoError::format(path, format!("TIFF: {e}")))?;
    crate::limits::image_size(
        path,
        "ImageWidth x ImageLength",
        &[w as usize, h as usize],
        8,
    )?;
    let data: Vec<f32> = match decoder
        .read_image()
        .map_err(|e| IoError::format(path, format!("TIFF image data: {e}")))?
    {
        DecodingResult::U8(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::U32(v) => v.into_iter().map(|x| x as f32).collect(),
        DecodingResult::I8(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::I16(v) => v.into_iter().map(f32::from).collect(),
        DecodingResult::I32(v) => v.into_iter().map(|x| x as f32).collect(),
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|x| x as f32).collect(),
        other => {
            return Err(IoError::format(
                path,
                format!(
                    "BitsPerSample/SampleFormat: expected 8, 16 or 32-bit integers or 32/64-bit \
                     floats, got {}",
                    match other {
                        DecodingResult::U64(_) | DecodingResult::I64(_) => "64-bit integers",
                        _ => "16-bit floats",
                    }
                ),
            ))
        }
    };
    Image2::new(w as usize, h as usize, data).map_err(|e| IoError::format(path, e.to_string()))
}

/// Write a 32-bit float greyscale TIFF (the DRR's values unchanged), atomically, its
/// ImageDescription stating `intensity` (see [`StatedIntensity`]) when given.
pub fn write_tiff_f32(
    path: &Path,
    image: &Image2<f32>,
    intensity: Option<fluoreg::IntensityModel>,
) -> Result<(), IoError> {
    write_tiff_pages(path, std::slice::from_ref(image), intensity)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::write_png16;

    #[test]
    fn tiff_float_and_png16_round_trip_and_colour_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let img = Image2::new(3, 2, vec![0.5f32, -1.25, 3.0, 7.75, 0.0, 1e-3]).unwrap();
        let tif = dir.path().join("drr.tif");
        write_tiff_f32(&tif, &img, None).unwrap();
        assert_eq!(read_image(&tif, 0).unwrap().image, img);
        let png = dir.path().join("drr.png");
        write_png16(&png, &img, (-1.25, 7.75), None).unwrap();
        let back = read_image(&png, 0).unwrap().image;
        assert_eq!(back.data[1], 0.0);
        assert_eq!(back.data[3], 65535.0);
        assert!((back.data[0] - (1.75 / 9.0 * 65535.0)).abs() <= 0.5);
        let rgb = dir.path().join("rgb.png");
        crate::write_png_rgb(&rgb, &Image2::new(1, 1, vec![[1u8, 2, 3]]).unwrap()).unwrap();
        let e = read_image(&rgb, 0).unwrap_err().to_string();
        assert!(e.contains("rgb.png") && e.contains("greyscale"), "{e}");
        let e = read_image(&png, 2).unwrap_err().to_string();
        assert!(e.contains("frame 2"), "{e}");
    }

    #[test]
    fn unknown_or_missing_files_say_what_was_expected() {
        let dir = tempfile::tempdir().unwrap();
        let txt = dir.path().join("notes.txt");
        std::fs::write(&txt, "hello").unwrap();
        let e = read_image(&txt, 0).unwrap_err().to_string();
        assert!(e.contains("notes.txt") && e.contains(".png"), "{e}");
        let e = read_volume(&txt, None).unwrap_err().to_string();
        assert!(e.contains("notes.txt") && e.contains(".nii"), "{e}");
        let e = read_volume(&dir.path().join("gone.nii"), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("gone.nii"), "{e}");
        // A PNG that is not one.
        let fake = dir.path().join("fake.png");
        std::fs::write(&fake, b"\x89PNG\r\n\x1a\n garbage").unwrap();
        let e = read_image(&fake, 0).unwrap_err().to_string();
        assert!(e.contains("fake.png"), "{e}");
        // A DICOM folder without DICOM files.
        let e = read_volume(dir.path(), None).unwrap_err().to_string();
        assert!(e.contains("DICOM"), "{e}");
    }
}
