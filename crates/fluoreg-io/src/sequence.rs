//! Image sequences (fluoroscopy): a folder of frames, a multi-frame (cine) DICOM image or a
//! multi-page TIFF, each frame read as [`crate::read_image`] reads an image.
//!
//! A folder's frames are its image files (`.png`, `.tif`, `.tiff`, `.dcm`, `.mha`) in the
//! natural order of their names (`frame_2` before `frame_10`: digit runs compare as numbers);
//! hidden names (a leading `.`, as fluoreg's own temporaries) and names ending in `.tmp` or
//! `.part` (a writer's file not yet renamed into place) are not frames.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use fluoreg::Image2;

use crate::{IoError, StatedIntensity, XrayImage};

/// What a sequence path holds.
#[derive(Clone, Debug)]
enum Frames {
    /// A folder's frame files, in natural order.
    Files(Vec<PathBuf>),
    /// A cine DICOM's or multi-page TIFF's frames, read once, their spacing and the file's
    /// intensity statement.
    Decoded(Vec<Image2<f32>>, Option<[f64; 2]>, Option<StatedIntensity>),
}

/// One view's image sequence.
#[derive(Clone, Debug)]
pub struct ImageSequence {
    /// The folder or file.
    pub path: PathBuf,
    frames: Frames,
    /// Each frame's acquisition time, seconds from the first, when the file states it (a cine
    /// DICOM's FrameTime (0018,1063)).
    pub times_s: Option<Vec<f64>>,
}

/// `a` before `b` in natural order: runs of ASCII digits compare by their numbers (then by
/// length, so that `01` follows `1`), the rest character by character.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return Ordering::Equal,
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(p), Some(q)) if p.is_ascii_digit() && q.is_ascii_digit() => {
                let run = |s: &[u8]| s.iter().take_while(|c| c.is_ascii_digit()).count();
                let (m, n) = (run(x), run(y));
                let trim = |s: &[u8]| {
                    let z = s.iter().take_while(|&&c| c == b'0').count();
                    s[z..].to_vec()
                };
                let (dx, dy) = (trim(&x[..m]), trim(&y[..n]));
                let order = dx
                    .len()
                    .cmp(&dy.len())
                    .then_with(|| dx.cmp(&dy))
                    .then_with(|| m.cmp(&n));
                if order != Ordering::Equal {
                    return order;
                }
                (x, y) = (&x[m..], &y[n..]);
            }
            (Some(p), Some(q)) => {
                if p != q {
                    return p.cmp(q);
                }
                (x, y) = (&x[1..], &y[1..]);
            }
        }
    }
}

/// Whether a folder entry's name is a frame (see the module documentation).
pub fn is_frame_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    !lower.starts_with('.')
        && !lower.ends_with(".tmp")
        && !lower.ends_with(".part")
        && [".png", ".tif", ".tiff", ".dcm", ".mha"]
            .iter()
            .any(|e| lower.ends_with(e))
}

/// A folder's frame files, in natural order.
pub fn frame_files(dir: &Path) -> Result<Vec<PathBuf>, IoError> {
    let entries = std::fs::read_dir(dir).map_err(|e| IoError::io(dir, e))?;
    let mut names = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| IoError::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if is_frame_name(&name) && entry.path().is_file() {
            names.push(name);
        }
    }
    names.sort_by(|a, b| natural_cmp(a, b));
    let limit = fluoreg::Limits::current();
    if names.len() as u64 > limit.max_runs {
        return Err(IoError::format(
            dir,
            format!(
                "frames: {} files, above the limit of {} (--limit runs=N)",
                names.len(),
                limit.max_runs
            ),
        ));
    }
    Ok(names.into_iter().map(|n| dir.join(n)).collect())
}

/// Frames of views acquired at their own rates paired by time: for each frame of `reference`
/// (times, s), the index in `other` of the frame nearest in time, or `None` where none lies
/// within half of `other`'s frame interval (a frame the other view did not take then).
pub fn pair_by_time(reference: &[f64], other: &[f64]) -> Vec<Option<usize>> {
    let interval = other
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    reference
        .iter()
        .map(|&t| {
            let nearest = (0..other.len())
                .min_by(|&a, &b| (other[a] - t).abs().total_cmp(&(other[b] - t).abs()))?;
            let within = if interval.is_finite() {
                0.5 * interval + 1e-9
            } else {
                f64::INFINITY
            };
            ((other[nearest] - t).abs() <= within).then_some(nearest)
        })
        .collect()
}

/// A cine whose C-arm turns from frame to frame (PositionerPrimaryAngle or
/// PositionerSecondaryAngle per frame, e.g. a rotational acquisition) is refused: a sequence's
/// frames share one geometry (its case view's).
fn refuse_moving_geometry(
    path: &Path,
    header: &crate::xray_header::XrayHeader,
) -> Result<(), IoError> {
    for (name, angles) in [
        ("PositionerPrimaryAngle (0018,1510)", &header.primary_deg),
        (
            "PositionerSecondaryAngle (0018,1511)",
            &header.secondary_deg,
        ),
    ] {
        let Some(a) = angles.value() else { continue };
        let (lo, hi) = a
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        if hi - lo > 0.01 {
            return Err(IoError::format(
                path,
                format!(
                    "{name}: the C-arm turns during the sequence ({lo} to {hi} degrees); a \
                     tracked sequence's frames share one geometry: give one frame (`image` and \
                     `frame`) per registration instead"
                ),
            ));
        }
    }
    Ok(())
}

/// Every page of a greyscale TIFF, and its intensity statement.
fn tiff_pages(path: &Path) -> Result<(Vec<Image2<f32>>, Option<StatedIntensity>), IoError> {
    let bytes = crate::limits::read_file(path)?;
    crate::formats::tiff_pages_of(path, &bytes)
}

impl ImageSequence {
    /// Open a sequence: a folder of frames, a multi-frame DICOM (every frame decoded once) or
    /// a TIFF (every page). A single image is a sequence of one frame. An empty folder is
    /// refused.
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let mut times = None;
        let frames = if path.is_dir() {
            let files = frame_files(path)?;
            if files.is_empty() {
                return Err(IoError::format(
                    path,
                    "frames: expected image files (.png, .tif, .tiff, .dcm, .mha) in the folder, found none",
                ));
            }
            Frames::Files(files)
        } else {
            let name = path.to_string_lossy().to_ascii_lowercase();
            crate::limits::regular_file(path)?;
            if name.ends_with(".tif") || name.ends_with(".tiff") {
                let (pages, stated) = tiff_pages(path)?;
                Frames::Decoded(pages, None, stated)
            } else if name.ends_with(".dcm")
                || name.ends_with(".dicom")
                || crate::dicom::has_dicom_marker(path)
            {
                let (images, info) = crate::read_dicom_cine(path)?;
                let header = crate::xray_header::read_xray_header(path)?;
                refuse_moving_geometry(path, &header)?;
                times = header
                    .frame_time_ms
                    .value()
                    .map(|ms| (0..images.len()).map(|k| k as f64 * ms / 1e3).collect());
                Frames::Decoded(images, info.pixel_spacing_mm, header.stated_intensity())
            } else {
                Frames::Files(vec![path.to_path_buf()])
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            frames,
            times_s: times,
        })
    }

    /// Frames in the sequence (so far, for a folder being written: see
    /// [`ImageSequence::refresh`]).
    pub fn len(&self) -> usize {
        match &self.frames {
            Frames::Files(f) => f.len(),
            Frames::Decoded(images, ..) => images.len(),
        }
    }

    /// Whether the sequence has no frame.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Frame `k` (0-based), read now for a folder.
    pub fn frame(&self, k: usize) -> Result<XrayImage, IoError> {
        match &self.frames {
            Frames::Files(files) => {
                let file = files.get(k).ok_or_else(|| self.past_end(k))?;
                crate::read_image(file, 0)
            }
            Frames::Decoded(images, spacing, stated) => Ok(XrayImage {
                image: images.get(k).ok_or_else(|| self.past_end(k))?.clone(),
                pixel_spacing_mm: *spacing,
                stated_intensity: stated.clone(),
            }),
        }
    }

    /// The file of frame `k` (the sequence's file for a cine or a multi-page TIFF).
    pub fn frame_path(&self, k: usize) -> PathBuf {
        match &self.frames {
            Frames::Files(files) => files.get(k).cloned().unwrap_or_else(|| self.path.clone()),
            Frames::Decoded(..) => self.path.clone(),
        }
    }

    /// Whether the sequence is a folder (whose frames can grow while it is followed).
    pub fn is_folder(&self) -> bool {
        self.path.is_dir()
    }

    /// List a folder's frames again (a live acquisition adds them); other sequences are
    /// unchanged. Returns the number of frames.
    pub fn refresh(&mut self) -> Result<usize, IoError> {
        if self.is_folder() {
            self.frames = Frames::Files(frame_files(&self.path)?);
        }
        Ok(self.len())
    }

    fn past_end(&self, k: usize) -> IoError {
        IoError::format(
            &self.path,
            format!(
                "frame {k}: the sequence has {} frames (0-based)",
                self.len()
            ),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sort_naturally_and_temporaries_are_not_frames() {
        let mut names = vec![
            "frame_10.png",
            "frame_2.png",
            "frame_1.png",
            "frame_01.png",
            "a.png",
        ];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            names,
            [
                "a.png",
                "frame_1.png",
                "frame_01.png",
                "frame_2.png",
                "frame_10.png"
            ]
        );
        assert!(is_frame_name("f_3.TIF") && is_frame_name("x.dcm"));
        assert!(!is_frame_name(".f_3.png.tmp-12-0") && !is_frame_name("f.png.part"));
        assert!(!is_frame_name("END") && !is_frame_name("notes.txt"));
    }

    #[test]
    fn a_cine_whose_c_arm_turns_is_refused_and_a_static_one_read_with_its_times() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cine.dcm");
        let positioner = fluoreg::Positioner {
            source_to_isocentre_mm: 800.0,
            source_to_detector_mm: 1200.0,
            primary_deg: 10.0,
            secondary_deg: 0.0,
            width: 4,
            height: 4,
            pixel_spacing_mm: [1.0, 1.0],
            orientation: None,
        };
        let frames: Vec<Image2<f32>> = (0..3).map(|k| Image2::filled(4, 4, k as f32)).collect();
        crate::write_xray_cine(
            &path,
            &frames,
            Some(50.0),
            &positioner,
            crate::XrayModality::Xa,
            None,
            fluoreg::IntensityModel::LineIntegral,
        )
        .unwrap();
        let seq = ImageSequence::open(&path).unwrap();
        assert_eq!(seq.len(), 3);
        assert_eq!(seq.times_s.as_deref(), Some(&[0.0, 0.05, 0.1][..]));
        let mut header = crate::xray_header::read_xray_header(&path).unwrap();
        assert!(refuse_moving_geometry(&path, &header).is_ok());
        header.primary_deg = crate::xray_header::Found::Value(vec![10.0, 12.0, 14.0]);
        let e = refuse_moving_geometry(&path, &header)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cine.dcm") && e.contains("PositionerPrimaryAngle"),
            "{e}"
        );
    }

    #[test]
    fn views_at_their_own_rates_pair_by_nearest_time() {
        // 15 and 7.5 frames per second: every other frame of the first has a partner.
        let fast: Vec<f64> = (0..6).map(|k| f64::from(k) / 15.0).collect();
        let slow: Vec<f64> = (0..3).map(|k| f64::from(k) / 7.5).collect();
        assert_eq!(pair_by_time(&slow, &fast), [Some(0), Some(2), Some(4)]);
        let back = pair_by_time(&fast, &slow);
        assert_eq!(back[0], Some(0));
        assert_eq!(back[2], Some(1));
        assert_eq!(back.iter().flatten().count(), 6, "{back:?}");
        // A frame far from every frame of the other view has none.
        assert_eq!(pair_by_time(&[10.0], &slow), [None]);
    }

    #[test]
    fn a_folder_reads_in_natural_order_and_a_tiff_by_page() {
        let dir = tempfile::tempdir().unwrap();
        for k in [1usize, 2, 10] {
            let image = Image2::filled(4, 3, k as f32);
            crate::write_tiff_f32(&dir.path().join(format!("f_{k}.tif")), &image, None).unwrap();
        }
        std::fs::write(dir.path().join("END"), b"").unwrap();
        let seq = ImageSequence::open(dir.path()).unwrap();
        assert_eq!(seq.len(), 3);
        let values: Vec<f32> = (0..3)
            .map(|k| seq.frame(k).unwrap().image.data[0])
            .collect();
        assert_eq!(values, [1.0, 2.0, 10.0]);
        let e = seq.frame(3).unwrap_err().to_string();
        assert!(e.contains("frame 3") && e.contains("3 frames"), "{e}");
        let pages = dir.path().join("pages.tiff");
        crate::formats::write_tiff_pages(
            &pages,
            &[Image2::filled(2, 2, 5.0), Image2::filled(2, 2, 6.0)],
            None,
        )
        .unwrap();
        let seq = ImageSequence::open(&pages).unwrap();
        assert_eq!(seq.len(), 2);
        assert_eq!(seq.frame(1).unwrap().image.data, vec![6.0; 4]);
        let empty = tempfile::tempdir().unwrap();
        let e = ImageSequence::open(empty.path()).unwrap_err().to_string();
        assert!(e.contains("found none"), "{e}");
    }
}
