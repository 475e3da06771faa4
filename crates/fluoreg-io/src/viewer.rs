//! Files that 3D Slicer and ITK open as they are: NRRD volumes and detector images placed in
//! the world, and ITK transform files (`.tfm`).
//!
//! Written by hand: both formats are a few lines of text (the NRRD data follows raw, little
//! endian), and no maintained crate writes them. docs/slicer.md says how the files fit together.
//!
//! **Frames.** fluoreg's CT frame is the volume file's own LPS frame; its world frame is the
//! C-arm's (x towards the patient's left, y posterior, z cranial: LPS for a supine patient on a
//! table along z). Both are written as `left-posterior-superior`, millimetres.

use std::io::Write;
use std::path::Path;

use fluoreg::{Camera, Image2, Volume};
use nalgebra::{Isometry3, Matrix4, Point3, Vector3};

use crate::atomic::atomic_write;
use crate::IoError;

/// Where a detector image lies in the world: its first pixel's centre and the world vectors
/// (mm, spacing included) from one column and one row to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorPlacement {
    /// The centre of pixel (0, 0), world frame, mm.
    pub first_pixel_mm: Point3<f64>,
    /// From a column to the next, world frame, mm.
    pub column_mm: Vector3<f64>,
    /// From a row to the next, world frame, mm.
    pub row_mm: Vector3<f64>,
}

impl DetectorPlacement {
    /// The detector plane of `camera`: where its pixels are in the world.
    pub fn of(camera: &Camera) -> Self {
        let (_, du, dv) = camera.pixel_direction_basis();
        Self {
            first_pixel_mm: camera.pixel_in_world(0.0, 0.0),
            column_mm: du,
            row_mm: dv,
        }
    }

    /// The third axis of a one-slice image: 1 mm along the detector's normal, away from the
    /// source side that `column x row` points to.
    fn normal_mm(&self) -> Vector3<f64> {
        self.column_mm.cross(&self.row_mm).normalize()
    }
}

/// `(x,y,z)` as NRRD writes a vector.
fn nrrd_vector(v: &Vector3<f64>) -> String {
    format!("({},{},{})", v.x, v.y, v.z)
}

fn write_nrrd(
    path: &Path,
    header: &str,
    payload: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), IoError> {
    atomic_write(path, |w| {
        w.write_all(header.as_bytes())?;
        payload(w)
    })
}

fn floats(data: &[f32]) -> impl FnOnce(&mut dyn Write) -> std::io::Result<()> + '_ {
    move |w| {
        for v in data {
            w.write_all(&v.to_le_bytes())?;
        }
        Ok(())
    }
}

/// Write a volume as an NRRD (float, raw, little endian) in the LPS frame of its grid
/// (`space directions` the axes with their spacing, `space origin` voxel 0's centre),
/// atomically. [`crate::read_nrrd`] reads it back.
pub fn write_nrrd_volume(path: &Path, volume: &Volume<f32>) -> Result<(), IoError> {
    let g = &volume.grid;
    let axes: Vec<String> = (0..3)
        .map(|a| nrrd_vector(&(g.direction.column(a) * g.spacing_mm[a])))
        .collect();
    let header = format!(
        "NRRD0004\n# fluoreg {}\ntype: float\ndimension: 3\nspace: left-posterior-superior\n\
         sizes: {} {} {}\nspace directions: {}\nkinds: domain domain domain\nendian: little\n\
         encoding: raw\nspace origin: {}\n\n",
        env!("CARGO_PKG_VERSION"),
        g.dims[0],
        g.dims[1],
        g.dims[2],
        axes.join(" "),
        nrrd_vector(&g.origin_mm),
    );
    write_nrrd(path, &header, floats(&volume.data))
}

/// The geometry lines of a one-slice image on the detector: sizes, space directions (column,
/// row, normal) and origin, after `leading` non-spatial axes (`none` directions).
fn detector_geometry(
    width: usize,
    height: usize,
    at: &DetectorPlacement,
    leading: &[(usize, &str)],
) -> String {
    let mut sizes: Vec<String> = leading.iter().map(|(n, _)| n.to_string()).collect();
    sizes.extend([width.to_string(), height.to_string(), "1".into()]);
    let mut directions: Vec<String> = leading.iter().map(|_| "none".to_string()).collect();
    directions.extend(
        [at.column_mm, at.row_mm, at.normal_mm()]
            .iter()
            .map(nrrd_vector),
    );
    let mut kinds: Vec<&str> = leading.iter().map(|(_, k)| *k).collect();
    kinds.extend(["domain"; 3]);
    format!(
        "dimension: {}\nspace: left-posterior-superior\nsizes: {}\nspace directions: {}\n\
         kinds: {}\nspace origin: {}\n",
        sizes.len(),
        sizes.join(" "),
        directions.join(" "),
        kinds.join(" "),
        nrrd_vector(&at.first_pixel_mm.coords),
    )
}

/// Write a detector image (a DRR or a target) as a one-slice NRRD volume (float) placed where
/// the detector is in the world, atomically: columns, rows and 1 mm along the detector's
/// normal. 3D Slicer shows it in place beside the registered CT.
pub fn write_nrrd_detector_image(
    path: &Path,
    image: &Image2<f32>,
    at: &DetectorPlacement,
) -> Result<(), IoError> {
    let header = format!(
        "NRRD0004\n# fluoreg {}: a detector image in the world frame\ntype: float\n{}\
         endian: little\nencoding: raw\n\n",
        env!("CARGO_PKG_VERSION"),
        detector_geometry(image.width, image.height, at, &[]),
    );
    write_nrrd(path, &header, floats(&image.data))
}

/// Write a colour detector image (an overlay) as a one-slice RGB NRRD (`uchar`, the colour
/// axis first) placed where the detector is in the world, atomically.
pub fn write_nrrd_detector_rgb(
    path: &Path,
    image: &Image2<[u8; 3]>,
    at: &DetectorPlacement,
) -> Result<(), IoError> {
    let header = format!(
        "NRRD0004\n# fluoreg {}: a colour detector image in the world frame\ntype: uchar\n{}\
         encoding: raw\n\n",
        env!("CARGO_PKG_VERSION"),
        detector_geometry(image.width, image.height, at, &[(3, "RGB-color")]),
    );
    write_nrrd(path, &header, |w| {
        for px in &image.data {
            w.write_all(px)?;
        }
        Ok(())
    })
}

/// The text of an ITK transform file holding `transform` as an `AffineTransform_double_3_3`
/// (nine matrix entries row by row, then the translation; centre at the origin), LPS, mm.
pub fn itk_transform_text(transform: &Isometry3<f64>) -> String {
    let m: Matrix4<f64> = transform.to_homogeneous();
    let mut parameters: Vec<String> = Vec::with_capacity(12);
    for r in 0..3 {
        for c in 0..3 {
            parameters.push(format!("{:?}", m[(r, c)]));
        }
    }
    for r in 0..3 {
        parameters.push(format!("{:?}", m[(r, 3)]));
    }
    format!(
        "#Insight Transform File V1.0\n#Transform 0\nTransform: AffineTransform_double_3_3\n\
         Parameters: {}\nFixedParameters: 0 0 0\n",
        parameters.join(" ")
    )
}

/// Write the registration's pose as an ITK transform file, atomically.
///
/// The file holds **`ct_from_world`** (the inverse of fluoreg's `world_from_ct`), because an
/// ITK transform file stores the resampling transform: it maps points of the fixed image's
/// space (the world: the C-arm and its X-ray views) to the moving image's (the CT), which is
/// what `itk::ResampleImageFilter` and SimpleITK's `Resample` need to bring the CT into the
/// world. 3D Slicer reads such a file as the inverse of its "to parent" transform, so applied
/// to the CT node it moves the CT by `world_from_ct`: onto the X-ray views where the
/// registration put it. Both frames LPS, mm (see the module's documentation).
pub fn write_itk_transform(path: &Path, world_from_ct: &Isometry3<f64>) -> Result<(), IoError> {
    let text = itk_transform_text(&world_from_ct.inverse());
    atomic_write(path, |w| w.write_all(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use fluoreg::{CArm, Grid3, Pose};
    use nalgebra::Matrix3;

    #[test]
    fn a_written_volume_reads_back_with_its_grid_and_values() {
        let direction = fluoreg::rotation_from_angles_deg([10.0, -20.0, 30.0]);
        let grid = Grid3::new(
            [3, 4, 5],
            Vector3::new(0.5, 0.75, 2.0),
            Vector3::new(-10.0, 20.5, 3.25),
            direction,
        )
        .unwrap();
        let data: Vec<f32> = (0..60).map(|v| v as f32 * 0.25 - 3.0).collect();
        let volume = Volume::new(grid, data).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.nrrd");
        write_nrrd_volume(&path, &volume).unwrap();
        let back = crate::read_nrrd(&path).unwrap();
        assert_eq!(back.data, volume.data);
        assert_eq!(back.grid.dims, volume.grid.dims);
        assert!((back.grid.spacing_mm - volume.grid.spacing_mm).norm() < 1e-12);
        assert!((back.grid.origin_mm - volume.grid.origin_mm).norm() < 1e-12);
        assert!((back.grid.direction - volume.grid.direction).abs().max() < 1e-12);
    }

    #[test]
    fn a_detector_image_is_placed_on_the_cameras_detector() {
        let camera = CArm::new(800.0, 1000.0, 4, 3, 1.5)
            .with_angles(30.0, 10.0)
            .camera()
            .unwrap();
        let at = DetectorPlacement::of(&camera);
        // Every pixel's centre, from the header's geometry, is the camera's pixel in the world
        // and projects back onto that pixel.
        for (u, v) in [(0.0, 0.0), (3.0, 0.0), (0.0, 2.0), (3.0, 2.0)] {
            let p = at.first_pixel_mm + at.column_mm * u + at.row_mm * v;
            assert!((p - camera.pixel_in_world(u, v)).norm() < 1e-9);
            let back = camera.project(&p).unwrap();
            assert!((back.x - u).abs() < 1e-9 && (back.y - v).abs() < 1e-9);
        }
        assert!((at.column_mm.norm() - 1.5).abs() < 1e-9);
        assert!(at.column_mm.dot(&at.row_mm).abs() < 1e-9);
        let image = Image2::new(4, 3, (0..12).map(|v| v as f32).collect()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.nrrd");
        write_nrrd_detector_image(&path, &image, &at).unwrap();
        // The header states the placement (fluoreg's reader refuses one-slice volumes, so the
        // header is read here as text), and the data follows it.
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("sizes: 4 3 1\n"), "{text}");
        let directions = format!(
            "space directions: {} {} {}\n",
            nrrd_vector(&at.column_mm),
            nrrd_vector(&at.row_mm),
            nrrd_vector(&at.column_mm.cross(&at.row_mm).normalize())
        );
        assert!(text.contains(&directions), "{text}");
        let origin = nrrd_vector(&camera.pixel_in_world(0.0, 0.0).coords);
        assert!(
            text.contains(&format!("space origin: {origin}\n")),
            "{text}"
        );
        assert_eq!(bytes.len() - text.find("\n\n").unwrap() - 2, 48);
        assert!(bytes.ends_with(&11.0f32.to_le_bytes()));
        let rgb = Image2::new(4, 3, vec![[1u8, 2, 3]; 12]).unwrap();
        let path = dir.path().join("o.nrrd");
        write_nrrd_detector_rgb(&path, &rgb, &at).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("sizes: 3 4 3 1\n"), "{text}");
        assert!(text.contains("kinds: RGB-color domain domain domain\n"));
        assert!(bytes.ends_with(&[1, 2, 3, 1, 2, 3]));
        assert_eq!(bytes.len() - text.find("\n\n").unwrap() - 2, 36);
    }

    #[test]
    fn the_transform_file_holds_ct_from_world_row_by_row() {
        let pose = Pose::new(
            [10.0, -5.0, 3.0, 20.0, -10.0, 5.0],
            Point3::new(1.0, 2.0, 3.0),
        );
        let world_from_ct = pose.world_from_ct();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("result.tfm");
        write_itk_transform(&path, &world_from_ct).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let line = |key: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(key))
                .unwrap_or_else(|| panic!("no {key} in {text}"))
                .split_whitespace()
                .map(|s| s.parse::<f64>().unwrap())
                .collect::<Vec<f64>>()
        };
        assert!(text.starts_with("#Insight Transform File V1.0\n"));
        let p = line("Parameters: ");
        assert_eq!(line("FixedParameters: "), vec![0.0; 3]);
        let m = Matrix3::from_row_slice(&p[..9]);
        let t = Vector3::new(p[9], p[10], p[11]);
        // ITK maps a world point x to m x + t: the CT point that world_from_ct puts at x.
        let x_ct = Point3::new(-7.0, 11.0, 2.5);
        let x_world = world_from_ct * x_ct;
        assert!((m * x_world.coords + t - x_ct.coords).norm() < 1e-12);
    }
}
