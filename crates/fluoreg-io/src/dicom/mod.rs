//! DICOM: CT series from a folder (into a volume in the LPS patient frame) and radiographs
//! (CR, DX, XA, RF; one frame of a multi-frame file) into images.
//!
//! Parsing and pixel decoding are dicom-rs's (`dicom-object`, `dicom-pixeldata` with the
//! pure-Rust OpenJPEG port for JPEG 2000, plus JPEG, RLE and deflate); the series assembly
//! (selection, ordering along the slice normal, spacing from the positions, the checks) is
//! ours.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, InMemDicomObject};
use dicom_pixeldata::{ConvertOptions, ModalityLutOption, PixelDecoder, VoiLutOption};
use fluoreg::{Grid3, Image2, Volume};
use nalgebra::{Matrix3, Vector3};

use crate::IoError;

mod frames;
use frames::{check_encapsulated_frames, check_native_pixel_length};

/// What was found in a series folder.
#[derive(Clone, Debug, PartialEq)]
pub struct DicomSeriesInfo {
    /// The SeriesInstanceUID read.
    pub series_uid: String,
    /// Every series in the folder: UID and slice count.
    pub series_found: Vec<(String, usize)>,
    /// Files that are not DICOM, or DICOM without pixel data (skipped).
    pub skipped: Vec<PathBuf>,
    /// SliceThickness as written (often differs from the spacing of the positions).
    pub slice_thickness_mm: Option<f64>,
    /// The transfer syntax UID of the first slice.
    pub transfer_syntax: String,
    /// PatientPosition (0018,5100) of the first slice (HFS, FFP, ...), when written.
    pub patient_position: Option<String>,
}

/// The raw attributes of one slice.
struct Slice {
    path: PathBuf,
    object: DefaultDicomObject,
    position: Vector3<f64>,
    row_dir: Vector3<f64>,
    col_dir: Vector3<f64>,
    pixel_spacing: [f64; 2],
    rows: usize,
    columns: usize,
}

pub(crate) fn floats(
    obj: &InMemDicomObject,
    tag: dicom_core::Tag,
    name: &str,
    n: usize,
    path: &Path,
) -> Result<Vec<f64>, IoError> {
    let element = obj
        .element_opt(tag)
        .ok()
        .flatten()
        .ok_or_else(|| IoError::format(path, format!("{name}: missing")))?;
    let v = element
        .to_multi_float64()
        .map_err(|e| IoError::format(path, format!("{name}: expected {n} numbers: {e}")))?;
    if v.len() != n || !v.iter().all(|x| x.is_finite()) {
        return Err(IoError::format(
            path,
            format!("{name}: expected {n} finite numbers, got {v:?}"),
        ));
    }
    Ok(v)
}

pub(crate) fn text(obj: &InMemDicomObject, tag: dicom_core::Tag) -> Option<String> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim().trim_end_matches('\0').to_string())
}

pub(crate) fn float_opt(obj: &InMemDicomObject, tag: dicom_core::Tag) -> Option<f64> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_float64().ok())
}

pub(crate) fn int(
    obj: &InMemDicomObject,
    tag: dicom_core::Tag,
    name: &str,
    path: &Path,
) -> Result<usize, IoError> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .ok_or_else(|| IoError::format(path, format!("{name}: missing")))?
        .to_int::<u32>()
        .map(|v| v as usize)
        .map_err(|e| IoError::format(path, format!("{name}: expected an integer: {e}")))
}

/// Stored pixel values of one frame, as `f32`, with no rescale and no window applied.
fn decoded_pixels<'a>(
    obj: &'a DefaultDicomObject,
    path: &Path,
) -> Result<dicom_pixeldata::DecodedPixelData<'a>, IoError> {
    check_native_pixel_length(obj, path)?;
    check_encapsulated_frames(obj, path)?;
    // A decoder that panics on data the checks above did not foresee is an error, not a
    // crash: the file is damaged either way.
    let decoded =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| obj.decode_pixel_data()))
            .map_err(|_| {
                IoError::format(
                    path,
                    "PixelData: cannot decode: the decoder failed on damaged data",
                )
            })?
            .map_err(|e| IoError::format(path, format!("PixelData: cannot decode: {e}")))?;
    if decoded.samples_per_pixel() != 1 {
        return Err(IoError::format(
            path,
            format!(
                "SamplesPerPixel: expected 1 (greyscale), got {}",
                decoded.samples_per_pixel()
            ),
        ));
    }
    Ok(decoded)
}

/// One frame's stored values, no LUT applied.
fn frame_values(
    decoded: &dicom_pixeldata::DecodedPixelData<'_>,
    frame: u32,
    path: &Path,
) -> Result<Vec<f32>, IoError> {
    let options = ConvertOptions::new()
        .with_modality_lut(ModalityLutOption::None)
        .with_voi_lut(VoiLutOption::Identity);
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        decoded.to_vec_frame_with_options::<f32>(frame, &options)
    }))
    .map_err(|_| {
        IoError::format(
            path,
            format!("PixelData frame {frame}: cannot decode: the decoder failed on damaged data"),
        )
    })?
    .map_err(|e| {
        IoError::format(
            path,
            format!("PixelData frame {frame}: cannot convert: {e}"),
        )
    })
}

fn rescale(obj: &DefaultDicomObject, path: &Path) -> Result<(f64, f64), IoError> {
    let slope = float_opt(obj, tags::RESCALE_SLOPE).unwrap_or(1.0);
    let intercept = float_opt(obj, tags::RESCALE_INTERCEPT).unwrap_or(0.0);
    if !(slope.is_finite() && intercept.is_finite() && slope != 0.0) {
        return Err(IoError::format(
            path,
            format!("RescaleSlope/RescaleIntercept: expected finite values, slope != 0, got {slope} / {intercept}"),
        ));
    }
    Ok((slope, intercept))
}

/// The DICOM file `path` parsed by dicom-rs (the inner result), after its element lengths
/// were checked against its size (`dicom_lengths`: a declared length past the end is refused,
/// the outer error, before dicom-rs zero-fills it).
pub(crate) fn open_checked(
    path: &Path,
) -> Result<Result<DefaultDicomObject, dicom_object::ReadError>, IoError> {
    let bytes = crate::limits::read_file(path)?;
    crate::dicom_lengths::check_element_lengths(path, &bytes)?;
    // `Auto`: the 128-byte preamble is detected (a file without one reads too).
    Ok(dicom_object::OpenFileOptions::new()
        .read_preamble(dicom_object::file::ReadPreamble::Auto)
        .from_reader(&bytes[..]))
}

/// Whether `path` is a regular file that starts like a DICOM Part 10 file (the "DICM" marker
/// after the preamble).
pub fn has_dicom_marker(path: &Path) -> bool {
    // Only a regular file is opened: opening a FIFO would wait for a writer.
    if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return false;
    }
    let mut head = [0u8; 132];
    std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
        .is_ok()
        && &head[128..132] == b"DICM"
}

/// One slice of a folder, `None` for a file that is not a DICOM image (a README, a DICOMDIR,
/// a structured report). A file that is DICOM but cannot be parsed (truncated, damaged), or an
/// image whose pixel data is missing, is an error naming it: dropping it silently would make a
/// thinner volume, or an uneven spacing blamed on its neighbour.
fn read_slice(path: &Path) -> Result<Option<(String, Slice)>, IoError> {
    let object = match open_checked(path)? {
        Ok(object) => object,
        Err(e) if has_dicom_marker(path) => {
            return Err(IoError::format(
                path,
                format!("not a readable DICOM file (truncated or damaged?): {e}"),
            ))
        }
        Err(_) => return Ok(None),
    };
    if object
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .is_none()
    {
        let is_image = [tags::IMAGE_POSITION_PATIENT, tags::ROWS]
            .iter()
            .any(|&tag| object.element_opt(tag).ok().flatten().is_some());
        if is_image {
            return Err(IoError::format(
                path,
                "PixelData: missing from an image slice (damaged or truncated?)",
            ));
        }
        return Ok(None);
    }
    let uid = text(&object, tags::SERIES_INSTANCE_UID)
        .ok_or_else(|| IoError::format(path, "SeriesInstanceUID: missing"))?;
    let position = floats(
        &object,
        tags::IMAGE_POSITION_PATIENT,
        "ImagePositionPatient",
        3,
        path,
    )?;
    let orientation = floats(
        &object,
        tags::IMAGE_ORIENTATION_PATIENT,
        "ImageOrientationPatient",
        6,
        path,
    )?;
    let spacing = floats(&object, tags::PIXEL_SPACING, "PixelSpacing", 2, path)?;
    if spacing.iter().any(|&s| s <= 0.0) {
        return Err(IoError::format(
            path,
            format!("PixelSpacing: expected two spacings > 0 mm, got {spacing:?}"),
        ));
    }
    let row_dir = Vector3::new(orientation[0], orientation[1], orientation[2]);
    let col_dir = Vector3::new(orientation[3], orientation[4], orientation[5]);
    if (row_dir.norm() - 1.0).abs() > 1e-3
        || (col_dir.norm() - 1.0).abs() > 1e-3
        || row_dir.dot(&col_dir).abs() > 1e-3
    {
        return Err(IoError::format(
            path,
            format!(
                "ImageOrientationPatient: expected two orthonormal directions, got {orientation:?}"
            ),
        ));
    }
    let rows = int(&object, tags::ROWS, "Rows", path)?;
    let columns = int(&object, tags::COLUMNS, "Columns", path)?;
    Ok(Some((
        uid,
        Slice {
            path: path.to_path_buf(),
            object,
            position: Vector3::new(position[0], position[1], position[2]),
            row_dir: row_dir.normalize(),
            col_dir: col_dir.normalize(),
            pixel_spacing: [spacing[0], spacing[1]],
            rows,
            columns,
        },
    )))
}

/// Read a CT series from the DICOM files of `folder` (not its subfolders) as a volume of
/// Hounsfield units (`RescaleSlope * stored + RescaleIntercept`), in the LPS patient frame.
///
/// - The series is `series_uid`, or the only one in the folder; with several and none chosen,
///   the error lists them. Files that are not DICOM images are skipped (and listed).
/// - Slices are sorted along the normal `n = row direction x column direction` by
///   `ImagePositionPatient . n`; the slice spacing comes from those positions, never from
///   SliceThickness. Voxel (i, j, k) is column i, row j of slice k; the grid's direction
///   columns are the row direction, the column direction and `n`.
/// - Refused with a clear error: slices that differ in size, spacing or orientation, two
///   slices at one position, uneven spacing (a missing slice), and a tilted series (positions
///   not along the normal: gantry tilt), since a volume here is a rectangular grid.
pub fn read_dicom_series(
    folder: &Path,
    series_uid: Option<&str>,
) -> Result<(Volume<f32>, DicomSeriesInfo), IoError> {
    let (mut series, skipped) = scan_folder(folder)?;
    let series_found: Vec<(String, usize)> = series
        .iter()
        .map(|(uid, s)| (uid.clone(), s.len()))
        .collect();
    let uid = choose_series(folder, &series, series_uid)?;
    let mut slices = series.remove(&uid).expect("chosen among the series found");
    if slices.len() < 2 {
        return Err(IoError::format(
            folder,
            format!(
                "series {uid}: expected at least 2 slices for a volume, got {}",
                slices.len()
            ),
        ));
    }
    check_alike(&slices)?;
    let (row_dir, col_dir) = (slices[0].row_dir, slices[0].col_dir);
    let normal = row_dir.cross(&col_dir).normalize();
    slices.sort_by(|a, b| a.position.dot(&normal).total_cmp(&b.position.dot(&normal)));
    let spacing_z = slice_spacing(&slices, &normal)?;
    let direction = Matrix3::from_columns(&[row_dir, col_dir, normal]);
    let volume = assemble(folder, &slices, direction, spacing_z)?;
    let info = DicomSeriesInfo {
        series_uid: uid,
        series_found,
        skipped,
        slice_thickness_mm: float_opt(&slices[0].object, tags::SLICE_THICKNESS),
        transfer_syntax: slices[0]
            .object
            .meta()
            .transfer_syntax()
            .trim_end_matches('\0')
            .to_string(),
        patient_position: slices[0]
            .object
            .element_opt(tags::PATIENT_POSITION)
            .ok()
            .flatten()
            .and_then(|e| e.to_str().ok().map(|s| s.trim().to_string()))
            .filter(|s| !s.is_empty()),
    };
    Ok((volume, info))
}

/// The slices of each series of a folder, by SeriesInstanceUID.
type SeriesSlices = BTreeMap<String, Vec<Slice>>;

/// The slices of every series in `folder` (its files, not its subfolders, in name order) and
/// the files that are not DICOM images.
fn scan_folder(folder: &Path) -> Result<(SeriesSlices, Vec<PathBuf>), IoError> {
    let entries = std::fs::read_dir(folder).map_err(|e| IoError::io(folder, e))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    let mut series: BTreeMap<String, Vec<Slice>> = BTreeMap::new();
    let mut skipped = Vec::new();
    for path in &paths {
        match read_slice(path)? {
            Some((uid, slice)) => series.entry(uid).or_default().push(slice),
            None => skipped.push(path.clone()),
        }
    }
    Ok((series, skipped))
}

/// The series to read: the one asked for, or the only one; an error lists what was found.
fn choose_series(
    folder: &Path,
    series: &SeriesSlices,
    asked: Option<&str>,
) -> Result<String, IoError> {
    let listing = || {
        series
            .iter()
            .map(|(uid, s)| format!("{uid} ({} slices)", s.len()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match asked {
        Some(uid) if series.contains_key(uid) => Ok(uid.to_string()),
        Some(uid) => Err(IoError::format(
            folder,
            format!(
                "SeriesInstanceUID: no series {uid} here; found {}",
                listing()
            ),
        )),
        None if series.len() == 1 => Ok(series.keys().next().cloned().unwrap_or_default()),
        None if series.is_empty() => Err(IoError::format(
            folder,
            "expected DICOM image files in the folder, found none",
        )),
        None => Err(IoError::format(
            folder,
            format!(
                "SeriesInstanceUID: the folder holds {} series; choose one: {}",
                series.len(),
                listing()
            ),
        )),
    }
}

/// Every slice has the first one's size, orientation and pixel spacing.
fn check_alike(slices: &[Slice]) -> Result<(), IoError> {
    let first = &slices[0];
    let (rows, columns, spacing2) = (first.rows, first.columns, first.pixel_spacing);
    for s in slices {
        if s.rows != rows || s.columns != columns {
            return Err(IoError::format(
                &s.path,
                format!("Rows/Columns: expected {rows} x {columns} like the series' other slices, got {} x {}", s.rows, s.columns),
            ));
        }
        if (s.row_dir - first.row_dir).norm() > 1e-4 || (s.col_dir - first.col_dir).norm() > 1e-4 {
            return Err(IoError::format(
                &s.path,
                "ImageOrientationPatient: differs from the series' other slices",
            ));
        }
        if (s.pixel_spacing[0] - spacing2[0]).abs() > 1e-4
            || (s.pixel_spacing[1] - spacing2[1]).abs() > 1e-4
        {
            return Err(IoError::format(
                &s.path,
                format!(
                    "PixelSpacing: expected {spacing2:?} like the other slices, got {:?}",
                    s.pixel_spacing
                ),
            ));
        }
    }
    Ok(())
}

/// The spacing of slices sorted along `normal`: the median gap, so that one missing slice
/// shows as the odd gap; refused for a duplicate position, uneven gaps or a tilted series.
fn slice_spacing(slices: &[Slice], normal: &Vector3<f64>) -> Result<f64, IoError> {
    let mut sorted: Vec<f64> = slices
        .windows(2)
        .map(|w| (w[1].position - w[0].position).dot(normal))
        .collect();
    sorted.sort_by(f64::total_cmp);
    let spacing_z = sorted[sorted.len() / 2];
    for (k, w) in slices.windows(2).enumerate() {
        let step = w[1].position - w[0].position;
        let along = step.dot(normal);
        if along < 1e-3 {
            return Err(IoError::format(
                &w[1].path,
                format!(
                    "ImagePositionPatient: at the same position as {} (a duplicate slice?)",
                    w[0].path.display()
                ),
            ));
        }
        if (along - spacing_z).abs() > 0.01 * spacing_z.max(0.1) {
            return Err(IoError::format(
                &w[1].path,
                format!(
                    "ImagePositionPatient: slices {k} and {} are {along:.3} mm apart, the series' \
                     spacing is {spacing_z:.3} mm: a missing slice or uneven spacing (not resampled)",
                    k + 1
                ),
            ));
        }
        let sideways = (step - normal * along).norm();
        if sideways > 0.01 * spacing_z.max(0.1) {
            return Err(IoError::format(
                &w[1].path,
                format!(
                    "ImagePositionPatient: moves {sideways:.3} mm across the slice plane from the \
                     previous slice: a tilted series (gantry tilt), not resampled"
                ),
            ));
        }
    }
    Ok(spacing_z)
}

/// Decode the sorted slices into one volume of HU (sizes checked against the limits first),
/// with the series' axis directions as the grid's.
fn assemble(
    folder: &Path,
    slices: &[Slice],
    direction: Matrix3<f64>,
    spacing_z: f64,
) -> Result<Volume<f32>, IoError> {
    let first = &slices[0];
    let (rows, columns) = (first.rows, first.columns);
    let plane = crate::limits::image_size(folder, "Rows x Columns", &[columns, rows], 4)?.count;
    let size = crate::limits::volume_size(
        folder,
        "Rows x Columns x slices",
        &[columns, rows, slices.len()],
        4,
    )?;
    let mut data = Vec::new();
    crate::limits::reserve(folder, &mut data, size.count, "the series' voxels")?;
    for s in slices {
        let (slope, intercept) = rescale(&s.object, &s.path)?;
        let raw = frame_values(&decoded_pixels(&s.object, &s.path)?, 0, &s.path)?;
        if raw.len() != plane {
            return Err(IoError::format(
                &s.path,
                format!(
                    "PixelData: expected {plane} pixels (Rows x Columns), got {}",
                    raw.len()
                ),
            ));
        }
        data.extend(raw.iter().map(|&v| (slope * v as f64 + intercept) as f32));
    }
    // PixelSpacing is (between rows, between columns): i runs along a row (column spacing).
    let grid = Grid3::new(
        [columns, rows, slices.len()],
        Vector3::new(first.pixel_spacing[1], first.pixel_spacing[0], spacing_z),
        first.position,
        direction,
    )
    .map_err(|e| IoError::format(folder, format!("series geometry: {e}")))?;
    let volume = Volume::new(grid, data).map_err(|e| IoError::format(folder, e.to_string()))?;
    volume
        .check_finite()
        .map_err(|e| IoError::format(folder, e.to_string()))?;
    Ok(volume)
}

/// A radiograph read from DICOM, with what the file says about it.
#[derive(Clone, Debug, PartialEq)]
pub struct DicomImage {
    /// Pixel values: stored values with the modality rescale applied, MONOCHROME1 inverted so
    /// that **larger always means more attenuation** (brighter on a conventional display, like
    /// a DRR's line integral).
    pub image: Image2<f32>,
    /// Detector pixel spacing `[between columns, between rows]`, mm: ImagerPixelSpacing
    /// (at the detector), else PixelSpacing; `None` when the file has neither.
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// Modality (CR, DX, XA, RF, ...).
    pub modality: String,
    /// MONOCHROME1 or MONOCHROME2.
    pub photometric: String,
    /// Frames in the file.
    pub frames: u32,
}

/// NumberOfFrames (1 when absent), checked to hold `frame`, and every frame's size checked
/// against the limits before the decoder allocates them (Rows or Columns = 0 refused too).
fn frame_count(
    object: &DefaultDicomObject,
    path: &Path,
    frame: u32,
    rows: usize,
    columns: usize,
) -> Result<u32, IoError> {
    let frames = object
        .element_opt(tags::NUMBER_OF_FRAMES)
        .ok()
        .flatten()
        .and_then(|e| e.to_int::<u32>().ok())
        .unwrap_or(1);
    if frame >= frames {
        return Err(IoError::format(
            path,
            format!("NumberOfFrames: frame {frame} asked, the file has {frames} (0-based)"),
        ));
    }
    crate::limits::image_size(
        path,
        "Rows x Columns x NumberOfFrames",
        &[columns, rows, frames as usize],
        2,
    )?;
    Ok(frames)
}

/// `[between columns, between rows]` at the detector: ImagerPixelSpacing, else PixelSpacing
/// (both stored row spacing first); `None` when absent or not positive.
fn detector_spacing(object: &DefaultDicomObject, path: &Path) -> Option<[f64; 2]> {
    floats(
        object,
        tags::IMAGER_PIXEL_SPACING,
        "ImagerPixelSpacing",
        2,
        path,
    )
    .or_else(|_| floats(object, tags::PIXEL_SPACING, "PixelSpacing", 2, path))
    .ok()
    .filter(|s| s.iter().all(|&v| v > 0.0))
    .map(|s| [s[1], s[0]])
}

/// Read frame `frame` (0-based) of a greyscale DICOM image. MONOCHROME1 (low values shown
/// bright) is inverted about the stored range `2^BitsStored - 1` (rescale applied after), so
/// that for every file larger values mean more attenuation. Errors name the file and the
/// attribute: no pixel data, colour images, a frame past the last, non-finite values.
pub fn read_dicom_image(path: &Path, frame: u32) -> Result<DicomImage, IoError> {
    let (mut images, info) = read_dicom_frames(path, frame..frame + 1)?;
    Ok(DicomImage {
        image: images.remove(0),
        ..info
    })
}

/// Every frame of a multi-frame (cine) DICOM image, decoded once, as
/// [`read_dicom_image`] reads one; the record's `image` is the first frame.
pub fn read_dicom_cine(path: &Path) -> Result<(Vec<Image2<f32>>, DicomImage), IoError> {
    let (_, info) = read_dicom_frames(path, 0..1)?;
    let (images, info) = read_dicom_frames(path, 0..info.frames)?;
    let first = images[0].clone();
    Ok((
        images,
        DicomImage {
            image: first,
            ..info
        },
    ))
}

/// The frames `which` of a greyscale DICOM image (the pixel data decoded once), and the
/// file's record with an empty image.
fn read_dicom_frames(
    path: &Path,
    which: std::ops::Range<u32>,
) -> Result<(Vec<Image2<f32>>, DicomImage), IoError> {
    crate::limits::regular_file(path)?;
    let object = open_checked(path)?
        .map_err(|e| IoError::format(path, format!("not a readable DICOM file: {e}")))?;
    if object
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .is_none()
    {
        return Err(IoError::format(path, "PixelData: missing (not an image)"));
    }
    let rows = int(&object, tags::ROWS, "Rows", path)?;
    let columns = int(&object, tags::COLUMNS, "Columns", path)?;
    let frames = frame_count(&object, path, which.end.saturating_sub(1), rows, columns)?;
    let photometric = text(&object, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_default();
    if photometric != "MONOCHROME1" && photometric != "MONOCHROME2" {
        return Err(IoError::format(
            path,
            format!("PhotometricInterpretation: expected MONOCHROME1 or MONOCHROME2, got {photometric:?}"),
        ));
    }
    let bits_stored = int(&object, tags::BITS_STORED, "BitsStored", path)?;
    let bits_allocated = int(&object, tags::BITS_ALLOCATED, "BitsAllocated", path)?;
    if !(1..=32).contains(&bits_allocated) || !(1..=bits_allocated).contains(&bits_stored) {
        return Err(IoError::format(
            path,
            format!(
                "BitsStored/BitsAllocated: expected 1 <= BitsStored <= BitsAllocated <= 32, got \
                 {bits_stored} / {bits_allocated}"
            ),
        ));
    }
    let (slope, intercept) = rescale(&object, path)?;
    let decoded = decoded_pixels(&object, path)?;
    let top = ((1u64 << bits_stored.min(32)) - 1) as f64;
    let mut images = Vec::with_capacity(which.len());
    for frame in which {
        let raw = frame_values(&decoded, frame, path)?;
        if raw.len() != rows * columns {
            return Err(IoError::format(
                path,
                format!(
                    "PixelData: expected {} pixels (Rows x Columns), got {}",
                    rows * columns,
                    raw.len()
                ),
            ));
        }
        let data: Vec<f32> = raw
            .iter()
            .map(|&v| {
                let v = if photometric == "MONOCHROME1" {
                    top - v as f64
                } else {
                    v as f64
                };
                (slope * v + intercept) as f32
            })
            .collect();
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(IoError::format(
                path,
                format!("PixelData: non-finite value at pixel {i} of frame {frame}"),
            ));
        }
        images.push(
            Image2::new(columns, rows, data).map_err(|e| IoError::format(path, e.to_string()))?,
        );
    }
    let spacing = detector_spacing(&object, path);
    Ok((
        images,
        DicomImage {
            image: Image2::filled(0, 0, 0.0),
            pixel_spacing_mm: spacing,
            modality: text(&object, tags::MODALITY).unwrap_or_default(),
            photometric,
            frames,
        },
    ))
}
