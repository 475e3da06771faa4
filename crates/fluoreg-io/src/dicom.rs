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

/// Refuses native (uncompressed) pixel data shorter than its attributes say, before the
/// decoder allocates the whole image for it: a few hundred bytes that claim 16384^2 pixels
/// would otherwise cost a gigabyte (found by fuzzing). Encapsulated (compressed) data has no
/// such bound beyond the limits.
fn check_native_pixel_length(obj: &DefaultDicomObject, path: &Path) -> Result<(), IoError> {
    let Some(len) = obj
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .and_then(|e| e.header().len.get())
    else {
        return Ok(()); // encapsulated (undefined length) or absent: the decoder says
    };
    let attribute = |tag, default: u64| {
        obj.element_opt(tag)
            .ok()
            .flatten()
            .and_then(|e| e.to_int::<u64>().ok())
            .unwrap_or(default)
    };
    let bits: u128 = [
        attribute(tags::ROWS, 0),
        attribute(tags::COLUMNS, 0),
        attribute(tags::NUMBER_OF_FRAMES, 1),
        attribute(tags::SAMPLES_PER_PIXEL, 1),
        attribute(tags::BITS_ALLOCATED, 16),
    ]
    .iter()
    .map(|&v| v as u128)
    .product();
    let needed = bits.div_ceil(8);
    if (len as u128) < needed {
        return Err(IoError::format(
            path,
            format!(
                "PixelData: {len} bytes, but Rows x Columns x NumberOfFrames x SamplesPerPixel x \
                 BitsAllocated need {needed} (truncated or damaged)"
            ),
        ));
    }
    Ok(())
}

/// Compressed frames checked against the header before a decoder sees them: an RLE frame's
/// segment header (PS3.5 G.3.1: the segment count that SamplesPerPixel x BitsAllocated / 8
/// gives, at most 15, the first offset 64, offsets increasing and within the fragment), and a
/// JPEG or JPEG 2000 frame's own size (its SOF or SIZ marker) against Rows x Columns, so
/// that neither an offset that lies nor a smaller image is read as the header's.
fn check_encapsulated_frames(obj: &DefaultDicomObject, path: &Path) -> Result<(), IoError> {
    let syntax = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches('\0')
        .to_string();
    let Some(fragments) = obj
        .element_opt(tags::PIXEL_DATA)
        .ok()
        .flatten()
        .and_then(|e| e.value().fragments())
    else {
        return Ok(());
    };
    let attribute = |tag, default: usize| {
        obj.element_opt(tag)
            .ok()
            .flatten()
            .and_then(|e| e.to_int::<usize>().ok())
            .unwrap_or(default)
    };
    let (rows, columns) = (attribute(tags::ROWS, 0), attribute(tags::COLUMNS, 0));
    let segments =
        attribute(tags::SAMPLES_PER_PIXEL, 1) * attribute(tags::BITS_ALLOCATED, 8).div_ceil(8);
    for (k, fragment) in fragments.iter().enumerate() {
        let at =
            |what: String| IoError::format(path, format!("PixelData fragment {}: {what}", k + 1));
        if syntax == "1.2.840.10008.1.2.5" {
            check_rle_header(fragment, segments).map_err(at)?;
            check_rle_segments(fragment, segments, rows * columns).map_err(at)?;
        } else if let Some((w, h)) = compressed_size(fragment) {
            if (w, h) != (columns, rows) {
                return Err(at(format!(
                    "its compressed image is {w} x {h} px, the header's Columns x Rows {columns} x {rows}"
                )));
            }
        }
    }
    Ok(())
}

/// An RLE frame's 64-byte header: `segments` segments, offsets from 64 up, inside the data.
fn check_rle_header(fragment: &[u8], segments: usize) -> Result<(), String> {
    let word = |i: usize| {
        fragment
            .get(4 * i..4 * i + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let count = word(0).ok_or("RLE header: expected 64 bytes, the fragment is shorter")?;
    if fragment.len() < 64 {
        return Err(format!(
            "RLE header: expected 64 bytes, got {}",
            fragment.len()
        ));
    }
    if count != segments || !(1..=15).contains(&count) {
        return Err(format!(
            "RLE header: {count} segments, expected {segments} (SamplesPerPixel x BitsAllocated / 8, at most 15)"
        ));
    }
    let mut previous = 0;
    for i in 1..=count {
        let offset = word(i).unwrap_or(0);
        let first_ok = i > 1 || offset == 64;
        if !first_ok || offset <= previous || offset >= fragment.len() {
            return Err(format!(
                "RLE header: segment {i} at offset {offset}, expected {} within the fragment's {} bytes",
                if i == 1 { "64".to_string() } else { format!("above {previous}") },
                fragment.len()
            ));
        }
        previous = offset;
    }
    Ok(())
}

/// Each RLE segment (after a header [`check_rle_header`] passed) decodes, by PackBits
/// (PS3.5 G.3.1: a byte `n` in 0..=127 copies the next `n + 1`, -127..=-1 repeats the next one
/// `1 - n` times, -128 does nothing), to at least `pixels` bytes within its own bytes: a
/// segment that ends early would leave the decoder's output short.
fn check_rle_segments(fragment: &[u8], segments: usize, pixels: usize) -> Result<(), String> {
    let offset = |i: usize| {
        let b = &fragment[4 * i..4 * i + 4];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize
    };
    for i in 1..=segments {
        let end = if i < segments {
            offset(i + 1)
        } else {
            fragment.len()
        };
        let segment = &fragment[offset(i)..end];
        let (mut at, mut produced) = (0usize, 0usize);
        while produced < pixels && at < segment.len() {
            let n = segment[at] as i8;
            at += 1;
            if n >= 0 {
                let run = (n as usize + 1).min(segment.len() - at);
                produced += run;
                at += n as usize + 1;
            } else if n != -128 {
                if at < segment.len() {
                    produced += (1 - isize::from(n)) as usize;
                }
                at += 1;
            }
        }
        if produced < pixels {
            return Err(format!(
                "RLE segment {i} decodes to {produced} bytes, expected Rows x Columns = {pixels}"
            ));
        }
    }
    Ok(())
}

/// The width and height a JPEG (its SOF marker) or JPEG 2000 codestream (its SIZ marker)
/// states, when the fragment starts one.
fn compressed_size(fragment: &[u8]) -> Option<(usize, usize)> {
    let be16 = |i: usize| {
        fragment
            .get(i..i + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
    };
    let be32 = |i: usize| {
        fragment
            .get(i..i + 4)
            .map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    match fragment.get(0..4)? {
        // JPEG 2000 codestream: SOC, then SIZ: Lsiz Rsiz Xsiz Ysiz XOsiz YOsiz.
        [0xFF, 0x4F, 0xFF, 0x51] => {
            let (x, y, xo, yo) = (be32(8)?, be32(12)?, be32(16)?, be32(20)?);
            Some((x.checked_sub(xo)?, y.checked_sub(yo)?))
        }
        [0xFF, 0xD8, ..] => {
            // Walk the marker segments to the first SOFn (not DHT C4, JPG C8, DAC CC).
            let mut i = 2;
            while i + 4 <= fragment.len() {
                if fragment[i] != 0xFF {
                    return None;
                }
                let marker = fragment[i + 1];
                let length = be16(i + 2)?;
                if (0xC0..=0xCF).contains(&marker) && ![0xC4, 0xC8, 0xCC].contains(&marker) {
                    return Some((be16(i + 7)?, be16(i + 5)?));
                }
                i += 2 + length;
            }
            None
        }
        _ => None,
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use dicom_core::value::PixelFragmentSequence;
    use dicom_core::{DataElement, VR};

    /// A 96 x 96 XA file written by fluoreg, its pixel data replaced by `fragment` under the
    /// transfer syntax `syntax`: what a damaged or lying compressed file looks like.
    fn encapsulated(dir: &Path, syntax: &str, fragment: Vec<u8>) -> PathBuf {
        let path = dir.join("native.dcm");
        let positioner = fluoreg::Positioner::from_camera(
            &fluoreg::CArm::new(850.0, 1020.0, 96, 96, 2.0)
                .camera()
                .unwrap(),
        )
        .unwrap();
        crate::write_xray_dicom(
            &path,
            &Image2::filled(96, 96, 100.0),
            &positioner,
            crate::XrayModality::Xa,
            None,
            fluoreg::IntensityModel::Processed,
        )
        .unwrap();
        let mut obj = dicom_object::open_file(&path).unwrap();
        obj.put(DataElement::new(
            tags::PIXEL_DATA,
            VR::OB,
            dicom_core::DicomValue::from(PixelFragmentSequence::new(vec![], vec![fragment])),
        ));
        obj.update_meta(|m| m.transfer_syntax = syntax.to_string());
        let out = dir.join("encapsulated.dcm");
        obj.write_to_file(&out).unwrap();
        out
    }

    /// An RLE header: `count`, then the offsets (the rest zero), then `data` bytes.
    fn rle(count: u32, offsets: &[u32], data: usize) -> Vec<u8> {
        let mut words = [0u32; 16];
        words[0] = count;
        words[1..=offsets.len()].copy_from_slice(offsets);
        let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        bytes.resize(64 + data, 0);
        bytes
    }

    #[test]
    fn rle_headers_that_lie_are_refused_naming_the_segment() {
        let dir = tempfile::tempdir().unwrap();
        // 16-bit greyscale: 2 segments. Fifteen segments, an offset past the data, a first
        // offset that is not 64, offsets that go back: each an error, never a panic.
        for (fragment, expected) in [
            (rle(15, &[64; 15], 100), "15 segments, expected 2"),
            (
                rle(2, &[64, 1 << 30], 100),
                "segment 2 at offset 1073741824",
            ),
            (
                rle(2, &[70, 80], 100),
                "segment 1 at offset 70, expected 64",
            ),
            (
                rle(2, &[64, 64], 100),
                "segment 2 at offset 64, expected above 64",
            ),
            (vec![2, 0, 0], "expected 64 bytes"),
        ] {
            let path = encapsulated(dir.path(), "1.2.840.10008.1.2.5", fragment);
            let e = read_dicom_image(&path, 0).unwrap_err().to_string();
            assert!(
                e.contains("encapsulated.dcm") && e.contains(expected),
                "{e}"
            );
        }
    }

    #[test]
    fn a_valid_rle_frame_passes_the_checks_and_decodes() {
        let dir = tempfile::tempdir().unwrap();
        // 96 x 96 px of stored value 100: each segment 72 replicate runs of 128 bytes
        // (control -127), the high bytes 0, the low bytes 100.
        let segment = |byte: u8| -> Vec<u8> { (0..72).flat_map(|_| [0x81, byte]).collect() };
        let (high, low) = (segment(0), segment(100));
        let mut fragment = rle(2, &[64, 64 + high.len() as u32], 0);
        fragment.extend(high);
        fragment.extend(low);
        let path = encapsulated(dir.path(), "1.2.840.10008.1.2.5", fragment);
        let image = read_dicom_image(&path, 0).unwrap().image;
        assert_eq!((image.width, image.height), (96, 96));
        assert!(
            image.data.iter().all(|&v| v == image.data[0]),
            "one stored value throughout"
        );
    }

    #[test]
    fn a_smaller_compressed_image_than_the_header_says_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        // A JPEG's SOI, then an SOF0 of a 40 x 40 image, in a 96 x 96 header.
        let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 0x00, 0x00];
        jpeg.extend([
            0xFF, 0xC0, 0x00, 0x0B, 0x08, 0x00, 40, 0x00, 40, 0x01, 0x01, 0x11, 0x00,
        ]);
        jpeg.extend([0xFF, 0xD9]);
        let path = encapsulated(dir.path(), "1.2.840.10008.1.2.4.50", jpeg);
        let e = read_dicom_image(&path, 0).unwrap_err().to_string();
        assert!(e.contains("40 x 40 px") && e.contains("96 x 96"), "{e}");
        // A JPEG 2000 codestream of 40 x 40: its SIZ marker says so.
        let mut j2k = vec![0xFF, 0x4F, 0xFF, 0x51, 0x00, 0x29, 0x00, 0x00];
        for v in [40u32, 40, 0, 0, 40, 40, 0, 0] {
            j2k.extend(v.to_be_bytes());
        }
        let path = encapsulated(dir.path(), "1.2.840.10008.1.2.4.90", j2k);
        let e = read_dicom_image(&path, 0).unwrap_err().to_string();
        assert!(e.contains("40 x 40 px"), "{e}");
        assert_eq!(
            compressed_size(&[0xFF, 0xD8, 0x12]),
            None,
            "not a marker: no size"
        );
    }
}

#[cfg(test)]
mod properties {
    use super::{check_rle_header, check_rle_segments, compressed_size};
    use proptest::prelude::*;

    proptest! {
        /// The header readers take numbers from any bytes without panicking.
        #[test]
        fn any_bytes_give_an_answer_never_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200), segments in 1usize..4) {
            if check_rle_header(&bytes, segments).is_ok() {
                let _ = check_rle_segments(&bytes, segments, 16);
            }
            let _ = compressed_size(&bytes);
        }

        /// Every header that follows PS3.5 G.3.1 passes: the count, 64 first, increasing
        /// offsets inside the fragment.
        #[test]
        fn a_well_formed_rle_header_passes(segments in 1usize..=15, gaps in proptest::collection::vec(1u32..50, 15), tail in 1usize..50) {
            let mut offsets = vec![64u32];
            for g in &gaps[..segments - 1] {
                offsets.push(offsets.last().unwrap() + g);
            }
            let mut words = [0u32; 16];
            words[0] = segments as u32;
            words[1..=segments].copy_from_slice(&offsets);
            let mut bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            bytes.resize(*offsets.last().unwrap() as usize + tail, 0);
            prop_assert_eq!(check_rle_header(&bytes, segments), Ok(()));
        }
    }
}
