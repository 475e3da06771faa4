//! Pinhole X-ray cameras: intrinsics, `camera_from_world`, 3x4 projection matrices, and a
//! C-arm builder.
//!
//! Camera frame: origin at the X-ray source, +z along the principal ray towards the detector,
//! +x along detector columns (increasing `u`), +y along rows (increasing `v`). A world point
//! maps to homogeneous pixel coordinates by `P = K [R | t]`; integer `(u, v)` are pixel centres.

use nalgebra::{
    Isometry3, Matrix3, Matrix3x4, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use crate::error::{Error, Result};

/// A calibrated pinhole X-ray view: intrinsics, pose of the source, detector size.
///
/// The detector plane lies at `z = sdd_mm` in the camera frame, where
/// `sdd_mm = fy * pixel_spacing_mm[1]`; the pixel `(u, v)` is the point `sdd_mm * K^-1 (u, v, 1)`.
///
/// A **mirrored** detector has `fx < 0`: its columns run along the camera's -x, so that the
/// image is seen from the detector's side looking back at the source (how radiographs are
/// displayed: a PA chest film shows the patient's left on the viewer's right). `fy` is always
/// positive; a detector mirrored in its rows is a column-mirrored one turned by 180 degrees.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    intrinsics: Matrix3<f64>,
    camera_from_world: Isometry3<f64>,
    width: usize,
    height: usize,
    pixel_spacing_mm: [f64; 2],
}

/// A matrix as its rows, for messages (nalgebra's `Debug` prints the column-major storage,
/// which reads as the transpose).
fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

impl Camera {
    /// A camera from intrinsics `K` (upper triangular, positive focal lengths in pixels; it is
    /// scaled so that `K[2][2] = 1`), the rigid `camera_from_world`, the detector size in pixels
    /// and the pixel spacing in mm (columns, rows). The focal lengths must describe one detector
    /// distance: `fx * spacing[0] = fy * spacing[1]` to 0.1 %.
    pub fn new(
        intrinsics: Matrix3<f64>,
        camera_from_world: Isometry3<f64>,
        width: usize,
        height: usize,
        pixel_spacing_mm: [f64; 2],
    ) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::invalid(
                "detector size",
                "at least 1 x 1 pixels",
                (width, height),
            ));
        }
        // The pixel count within the limits before any image of this detector is allocated.
        crate::limits::Limits::current().image("detector size", &[width, height], 4)?;
        for (i, s) in pixel_spacing_mm.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                return Err(Error::invalid(
                    format!("pixel_spacing_mm[{i}]"),
                    "a finite spacing > 0 mm",
                    s,
                ));
            }
        }
        let k22 = intrinsics[(2, 2)];
        if !intrinsics.iter().all(|v| v.is_finite()) || k22 <= 0.0 {
            return Err(Error::invalid(
                "intrinsics",
                "a finite matrix with K[2][2] > 0",
                rows(&intrinsics),
            ));
        }
        let k = intrinsics / k22;
        if k[(1, 0)].abs() > 1e-9 || k[(2, 0)].abs() > 1e-9 || k[(2, 1)].abs() > 1e-9 {
            return Err(Error::invalid(
                "intrinsics",
                "an upper triangular matrix",
                rows(&k),
            ));
        }
        if k[(0, 0)] == 0.0 || k[(1, 1)] <= 0.0 {
            return Err(Error::invalid(
                "intrinsics",
                "focal lengths fx != 0 (negative: a mirrored detector), fy > 0 (pixels)",
                (k[(0, 0)], k[(1, 1)]),
            ));
        }
        let (dx, dy) = (
            k[(0, 0)].abs() * pixel_spacing_mm[0],
            k[(1, 1)] * pixel_spacing_mm[1],
        );
        if (dx - dy).abs() > 1e-3 * dx.max(dy) {
            return Err(Error::invalid(
                "intrinsics and pixel spacing",
                "one source-to-detector distance (|fx| * spacing_u == fy * spacing_v)",
                (dx, dy),
            ));
        }
        Ok(Self {
            intrinsics: k,
            camera_from_world,
            width,
            height,
            pixel_spacing_mm,
        })
    }

    /// A camera from any 3x4 projection matrix, decomposed by RQ into `K [R | t]`.
    ///
    /// A projection matrix is defined up to scale, and its sign alone cannot say on which side
    /// of the source the scene lies. The sign is chosen so that the **world origin (the
    /// isocentre) is in front of the source**; a left-handed left 3x3 block is then a mirrored
    /// detector (`fx < 0`, see [`Camera`]). Only where the origin lies in the source's own
    /// plane does the sign fall back to a right-handed block.
    pub fn from_projection_matrix(
        p: &Matrix3x4<f64>,
        width: usize,
        height: usize,
        pixel_spacing_mm: [f64; 2],
    ) -> Result<Self> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(
                "projection matrix",
                "finite entries",
                rows(p),
            ));
        }
        // A projection matrix is homogeneous (any non-zero multiple is the same camera):
        // divided first by the largest entry of its third row's direction part (a norm that
        // cannot overflow), so that a matrix written as 1e200 times another is judged as that
        // one, not overflowed into "singular".
        let row3 = p.fixed_view::<1, 3>(2, 0).amax();
        let given = p;
        let p = &if row3 > 0.0 && row3.is_finite() {
            p / row3
        } else {
            *p
        };
        let mut m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
        let mut p4: Vector3<f64> = p.column(3).into_owned();
        let det = m.determinant();
        if det.abs() <= 1e-12 * m.norm().powi(3) {
            return Err(Error::invalid(
                "projection matrix",
                "a non-singular left 3x3 block (a finite pinhole camera)",
                rows(given),
            ));
        }
        // The origin's depth has the sign of P[2][3] (row 3 of P is K22 (r3, t_z), K22 > 0).
        let origin_depth = p4[2];
        let flip = if origin_depth.abs() > 1e-12 * p.norm() {
            origin_depth < 0.0
        } else {
            det < 0.0
        };
        if flip {
            m = -m;
            p4 = -p4;
        }
        let (mut k, mut r) = rq3(&m);
        // K's last two diagonal entries positive (K D, D R with D = diag(1, +-1, +-1)), then
        // R proper: where det R < 0 the detector is mirrored and fx takes the sign.
        for i in 1..3 {
            if k[(i, i)] < 0.0 {
                k.column_mut(i).neg_mut();
                r.row_mut(i).neg_mut();
            }
        }
        if r.determinant() < 0.0 {
            k.column_mut(0).neg_mut();
            r.row_mut(0).neg_mut();
        }
        let t = k.try_inverse().expect("K is non-singular") * p4;
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let camera_from_world = Isometry3::from_parts(Translation3::from(t), rotation);
        Self::new(k, camera_from_world, width, height, pixel_spacing_mm)
    }

    /// A camera from where its parts are: the source, the detector pixel `(0, 0)`'s centre, the
    /// unit directions of increasing column and row on the detector (world frame, mm). The
    /// detector may be seen from either side: columns x rows pointing away from the source is
    /// a direct detector, towards it a mirrored one (see [`Camera`]).
    pub fn from_detector(
        source_in_world: Point3<f64>,
        first_pixel_in_world: Point3<f64>,
        column_direction: Vector3<f64>,
        row_direction: Vector3<f64>,
        width: usize,
        height: usize,
        pixel_spacing_mm: [f64; 2],
    ) -> Result<Self> {
        let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        if !(finite(&source_in_world.coords)
            && finite(&first_pixel_in_world.coords)
            && finite(&column_direction)
            && finite(&row_direction))
        {
            return Err(Error::invalid(
                "detector geometry",
                "finite source, detector and directions",
                (source_in_world, first_pixel_in_world),
            ));
        }
        let (eu, ev) = (column_direction.normalize(), row_direction.normalize());
        if eu.dot(&ev).abs() > 1e-6 || !eu.norm().is_finite() || !ev.norm().is_finite() {
            return Err(Error::invalid(
                "detector directions",
                "two perpendicular non-zero directions (columns, rows)",
                (column_direction, row_direction),
            ));
        }
        let normal = eu.cross(&ev);
        let height_above = (first_pixel_in_world - source_in_world).dot(&normal);
        if height_above.abs() < 1e-6 {
            return Err(Error::invalid(
                "detector geometry",
                "a source off the detector's plane",
                (source_in_world, first_pixel_in_world),
            ));
        }
        // Camera axes: z from the source towards the plane, y along the rows, x = y x z.
        let z = normal * height_above.signum();
        let mirrored = height_above < 0.0;
        let x = if mirrored { -eu } else { eu };
        let world_from_camera_r = Matrix3::from_columns(&[x, ev, z]);
        let sdd = height_above.abs();
        // Where the source's foot on the plane falls, in pixels.
        let foot = source_in_world + z * sdd - first_pixel_in_world;
        let (cx, cy) = (
            foot.dot(&eu) / pixel_spacing_mm[0],
            foot.dot(&ev) / pixel_spacing_mm[1],
        );
        let fx = sdd / pixel_spacing_mm[0] * if mirrored { -1.0 } else { 1.0 };
        let k = Matrix3::new(
            fx,
            0.0,
            cx,
            0.0,
            sdd / pixel_spacing_mm[1],
            cy,
            0.0,
            0.0,
            1.0,
        );
        let world_from_camera = Isometry3::from_parts(
            Translation3::from(source_in_world.coords),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                world_from_camera_r,
            )),
        );
        Self::new(
            k,
            world_from_camera.inverse(),
            width,
            height,
            pixel_spacing_mm,
        )
    }

    /// Whether the detector is mirrored (`fx < 0`): its columns x rows point towards the
    /// source, as a radiograph is displayed (see [`Camera`]).
    pub fn is_mirrored(&self) -> bool {
        self.intrinsics[(0, 0)] < 0.0
    }

    /// The unit directions of increasing column and row on the detector, world frame.
    pub fn detector_directions(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (_, du, dv) = self.pixel_direction_basis();
        (du.normalize(), dv.normalize())
    }

    /// Intrinsics `K`, with `K[2][2] = 1`.
    pub fn intrinsics(&self) -> &Matrix3<f64> {
        &self.intrinsics
    }

    /// The rigid map from world to camera coordinates.
    pub fn camera_from_world(&self) -> &Isometry3<f64> {
        &self.camera_from_world
    }

    /// Detector columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Detector rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Pixel spacing in mm, `[columns, rows]`.
    pub fn pixel_spacing_mm(&self) -> [f64; 2] {
        self.pixel_spacing_mm
    }

    /// Source-to-detector distance (mm), along the principal ray.
    pub fn sdd_mm(&self) -> f64 {
        self.intrinsics[(1, 1)] * self.pixel_spacing_mm[1]
    }

    /// The 3x4 projection matrix `P = K [R | t]` mapping world points to homogeneous pixels.
    pub fn projection_matrix(&self) -> Matrix3x4<f64> {
        let rt = self.camera_from_world.to_homogeneous();
        self.intrinsics * rt.fixed_view::<3, 4>(0, 0)
    }

    /// The X-ray source (the camera centre) in world coordinates.
    pub fn source_in_world(&self) -> Point3<f64> {
        self.camera_from_world.inverse() * Point3::origin()
    }

    /// The pixel `(u, v)` (column, row; integers are pixel centres) a world point projects to,
    /// or `None` when the point is not in front of the source.
    pub fn project(&self, p_in_world: &Point3<f64>) -> Option<Point2<f64>> {
        let p_in_camera = self.camera_from_world * p_in_world;
        if p_in_camera.z <= 0.0 {
            return None;
        }
        let h = self.intrinsics * p_in_camera.coords;
        Some(Point2::new(h.x / h.z, h.y / h.z))
    }

    /// The point of pixel `(u, v)` on the detector plane, in world coordinates.
    pub fn pixel_in_world(&self, u: f64, v: f64) -> Point3<f64> {
        let (d0, du, dv) = self.pixel_direction_basis();
        self.source_in_world() + d0 + du * u + dv * v
    }

    /// The ray from the source to pixel `(u, v)`: `(origin, direction)` in world coordinates,
    /// with `origin + 1.0 * direction` on the detector.
    pub fn ray_through_pixel(&self, u: f64, v: f64) -> (Point3<f64>, Vector3<f64>) {
        let (d0, du, dv) = self.pixel_direction_basis();
        (self.source_in_world(), d0 + du * u + dv * v)
    }

    /// The source-to-pixel vector is affine in the pixel coordinates:
    /// `direction(u, v) = d0 + u * du + v * dv` (world frame, mm). Renderers step rays with it.
    pub fn pixel_direction_basis(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let k_inv = self
            .intrinsics
            .try_inverse()
            .expect("validated intrinsics are invertible");
        let world_from_camera = self.camera_from_world.rotation.inverse();
        let sdd = self.sdd_mm();
        let col = |i: usize| world_from_camera * (k_inv.column(i).into_owned() * sdd);
        (col(2), col(0), col(1))
    }

    /// The camera of the next coarser pyramid level: half the pixels (rounded down), twice the
    /// spacing, coarse pixel `u'` centred on fine `2u' + 0.5`, so `u' = (u + 0.5) / 2 - 0.5`.
    pub fn downsampled(&self) -> Result<Self> {
        let s = Matrix3::new(0.5, 0.0, -0.25, 0.0, 0.5, -0.25, 0.0, 0.0, 1.0);
        Self::new(
            s * self.intrinsics,
            self.camera_from_world,
            (self.width / 2).max(1),
            (self.height / 2).max(1),
            [
                self.pixel_spacing_mm[0] * 2.0,
                self.pixel_spacing_mm[1] * 2.0,
            ],
        )
    }
}

/// RQ decomposition of a 3x3 matrix, `m = r * q` with `r` upper triangular and `q` orthogonal,
/// via the QR decomposition of the row-reversed transpose.
fn rq3(m: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    let flip = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (flip * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    (flip * r.transpose() * flip, flip * q.transpose())
}

/// A C-arm with its isocentre at the world origin, described as a radiographer would.
///
/// At `primary_deg = secondary_deg = 0` it is the reference AP geometry of docs/reference-geometry.md (world =
/// patient LPS): the source at `(0, -sid, 0)` (anterior), the detector centred at
/// `(0, sdd - sid, 0)` with normal +y, columns along +x (towards the patient's left) and rows
/// along -z (row 0 most superior).
///
/// The angles then rotate source and detector rigidly about the isocentre: first the secondary
/// angle about the world x axis, positive moving the source towards the head (+z, cranial);
/// then the primary angle about the world z axis, positive moving the source towards the
/// patient's left (+x). At `primary_deg = 90` the source is at `(sid, 0, 0)`: a lateral view
/// with the detector on the patient's right. (These signs describe the source's motion; the
/// clinical LAO/RAO and CRA/CAU names describe the detector's, which moves the opposite way.)
#[derive(Clone, Debug, PartialEq)]
pub struct CArm {
    /// Source-to-isocentre distance, mm.
    pub sid_mm: f64,
    /// Source-to-detector distance, mm.
    pub sdd_mm: f64,
    /// Detector columns.
    pub width: usize,
    /// Detector rows.
    pub height: usize,
    /// Pixel spacing `[columns, rows]`, mm.
    pub pixel_spacing_mm: [f64; 2],
    /// Principal point in pixels `[u, v]`; `None` is the detector centre `((W-1)/2, (H-1)/2)`.
    pub principal_point_px: Option<[f64; 2]>,
    /// Rotation about the world z axis, degrees (see the type's documentation for the sign).
    pub primary_deg: f64,
    /// Rotation about the world x axis, degrees (see the type's documentation for the sign).
    pub secondary_deg: f64,
}

/// Source-to-isocentre distance of the reference geometry (docs/reference-geometry.md), mm.
pub const REFERENCE_SID_MM: f64 = 850.0;
/// Source-to-detector distance of the reference geometry (docs/reference-geometry.md), mm.
pub const REFERENCE_SDD_MM: f64 = 1020.0;

impl CArm {
    /// The reference C-arm of docs/reference-geometry.md (source 850 mm from the isocentre,
    /// detector 1020 mm from the source) at the AP position, with a `width` x `height` detector
    /// of square `pixel_mm` pixels.
    ///
    /// ```
    /// let camera = fluoreg::CArm::reference(256, 256, 1.5).camera()?;
    /// // The source 850 mm anterior of the isocentre (world = patient LPS).
    /// assert!((camera.source_in_world() - nalgebra::Point3::new(0.0, -850.0, 0.0)).norm() < 1e-9);
    /// # Ok::<(), fluoreg::Error>(())
    /// ```
    pub fn reference(width: usize, height: usize, pixel_mm: f64) -> Self {
        Self::new(REFERENCE_SID_MM, REFERENCE_SDD_MM, width, height, pixel_mm)
    }

    /// A C-arm at the AP position (both angles 0) with a centred principal point.
    pub fn new(sid_mm: f64, sdd_mm: f64, width: usize, height: usize, pixel_mm: f64) -> Self {
        Self {
            sid_mm,
            sdd_mm,
            width,
            height,
            pixel_spacing_mm: [pixel_mm, pixel_mm],
            principal_point_px: None,
            primary_deg: 0.0,
            secondary_deg: 0.0,
        }
    }

    /// The same C-arm at other angles (degrees).
    pub fn with_angles(mut self, primary_deg: f64, secondary_deg: f64) -> Self {
        self.primary_deg = primary_deg;
        self.secondary_deg = secondary_deg;
        self
    }

    /// The camera of this C-arm position.
    pub fn camera(&self) -> Result<Camera> {
        if !(self.sid_mm.is_finite() && self.sid_mm > 0.0) {
            return Err(Error::invalid(
                "sid_mm",
                "a finite distance > 0 mm",
                self.sid_mm,
            ));
        }
        if !(self.sdd_mm.is_finite() && self.sdd_mm > self.sid_mm) {
            return Err(Error::invalid(
                "sdd_mm",
                format!("a finite distance > sid_mm ({} mm)", self.sid_mm),
                self.sdd_mm,
            ));
        }
        if !(self.primary_deg.is_finite() && self.secondary_deg.is_finite()) {
            return Err(Error::invalid(
                "primary_deg / secondary_deg",
                "finite angles in degrees",
                (self.primary_deg, self.secondary_deg),
            ));
        }
        let [su, sv] = self.pixel_spacing_mm;
        let [cx, cy] = self.principal_point_px.unwrap_or([
            (self.width as f64 - 1.0) * 0.5,
            (self.height as f64 - 1.0) * 0.5,
        ]);
        let k = Matrix3::new(
            self.sdd_mm / su,
            0.0,
            cx,
            0.0,
            self.sdd_mm / sv,
            cy,
            0.0,
            0.0,
            1.0,
        );
        // Columns: camera x, y, z axes in world coordinates at the AP position.
        let axes_ap = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0);
        let q = Rotation3::from_axis_angle(&Vector3::z_axis(), self.primary_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), -self.secondary_deg.to_radians());
        let world_from_camera_r = q.into_inner() * axes_ap;
        let source_in_world = q * Vector3::new(0.0, -self.sid_mm, 0.0);
        let world_from_camera = Isometry3::from_parts(
            Translation3::from(source_in_world),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                world_from_camera_r,
            )),
        );
        Camera::new(
            k,
            world_from_camera.inverse(),
            self.width,
            self.height,
            self.pixel_spacing_mm,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_ap() -> Camera {
        CArm::reference(256, 256, 1.5).camera().unwrap()
    }

    #[test]
    fn ap_view_matches_the_reference_geometry() {
        let cam = reference_ap();
        assert!((cam.source_in_world() - Point3::new(0.0, -850.0, 0.0)).norm() < 1e-9);
        // Pixel (r, c) centre = D + (c - 127.5) p u + (r - 127.5) p v, D = (0, 170, 0).
        let p = cam.pixel_in_world(10.0, 200.0);
        let expected = Point3::new((10.0 - 127.5) * 1.5, 170.0, -(200.0 - 127.5) * 1.5);
        assert!((p - expected).norm() < 1e-9, "{p} vs {expected}");
        assert!((cam.sdd_mm() - 1020.0).abs() < 1e-9);
    }

    #[test]
    fn a_points_pixel_is_where_the_source_ray_meets_the_detector() {
        let cam = CArm::new(800.0, 1200.0, 300, 200, 0.9)
            .with_angles(35.0, -20.0)
            .camera()
            .unwrap();
        let s = cam.source_in_world();
        let x = Point3::new(30.0, -45.0, 60.0);
        // Intersect the line s -> x with the detector plane, found from three pixel centres.
        let (p00, p10, p01) = (
            cam.pixel_in_world(0.0, 0.0),
            cam.pixel_in_world(1.0, 0.0),
            cam.pixel_in_world(0.0, 1.0),
        );
        let eu = p10 - p00;
        let ev = p01 - p00;
        let n = eu.cross(&ev);
        let d = x - s;
        let lambda = n.dot(&(p00 - s)) / n.dot(&d);
        let hit = s + d * lambda;
        let u = (hit - p00).dot(&eu) / eu.norm_squared();
        let v = (hit - p00).dot(&ev) / ev.norm_squared();
        let projected = cam.project(&x).unwrap();
        assert!((projected.x - u).abs() < 1e-9 && (projected.y - v).abs() < 1e-9);
        // Behind the source: no pixel.
        let behind = s + (s - x);
        assert!(cam.project(&behind).is_none());
    }

    #[test]
    fn ap_and_lateral_views_see_a_marker_where_expected() {
        let ap = reference_ap();
        let lat = CArm::reference(256, 256, 1.5)
            .with_angles(90.0, 0.0)
            .camera()
            .unwrap();
        // The isocentre is at the detector centre in both views.
        for cam in [&ap, &lat] {
            let c = cam.project(&Point3::origin()).unwrap();
            assert!((c - Point2::new(127.5, 127.5)).norm() < 1e-9);
        }
        // A marker 10 mm to the patient's left (+x) and 20 mm superior (+z) at the isocentre
        // depth: magnified by 1020/850 = 1.2, so 8 px right and 16 px up in AP.
        let m = Point3::new(10.0, 0.0, 20.0);
        let p = ap.project(&m).unwrap();
        assert!(
            (p - Point2::new(127.5 + 8.0, 127.5 - 16.0)).norm() < 1e-9,
            "{p}"
        );
        // Lateral: source at +x (patient left); u runs along +y (posterior). The marker sits
        // 10 mm towards the source, so its magnification is 1020 / 840; 20 mm up.
        assert!((lat.source_in_world() - Point3::new(850.0, 0.0, 0.0)).norm() < 1e-9);
        let p = lat.project(&m).unwrap();
        let mag = 1020.0 / 840.0;
        assert!(
            (p - Point2::new(127.5, 127.5 - 20.0 * mag / 1.5)).norm() < 1e-9,
            "{p}"
        );
        let posterior = lat.project(&Point3::new(0.0, 15.0, 0.0)).unwrap();
        assert!((posterior.x - (127.5 + 15.0 * 1.2 / 1.5)).abs() < 1e-9);
        // Secondary angle: the source moves towards the head.
        let cra = CArm::reference(64, 64, 1.0)
            .with_angles(0.0, 30.0)
            .camera()
            .unwrap();
        assert!(cra.source_in_world().z > 400.0);
    }

    #[test]
    fn projection_matrix_round_trips_through_rq() {
        let cam = CArm::new(700.0, 1100.0, 128, 96, 1.2)
            .with_angles(-60.0, 15.0)
            .camera()
            .unwrap();
        let p = cam.projection_matrix();
        for scale in [1.0, -3.5, 1e-3] {
            let back = Camera::from_projection_matrix(&(p * scale), 128, 96, [1.2, 1.2]).unwrap();
            assert!((back.intrinsics() - cam.intrinsics()).abs().max() < 1e-6);
            assert!((back.source_in_world() - cam.source_in_world()).norm() < 1e-6);
            let x = Point3::new(12.0, -7.0, 30.0);
            assert!((back.project(&x).unwrap() - cam.project(&x).unwrap()).norm() < 1e-9);
        }
    }

    #[test]
    fn mirrored_detectors_round_trip_through_the_projection_matrix() {
        // Seen from the detector: columns to -x at a source on -y (the mirror of the AP view).
        let cam = Camera::from_detector(
            Point3::new(0.0, -800.0, 0.0),
            Point3::new(60.0, 300.0, 50.0),
            -Vector3::x(),
            -Vector3::z(),
            100,
            90,
            [1.2, 1.2],
        )
        .unwrap();
        assert!(cam.is_mirrored());
        assert!((cam.sdd_mm() - 1100.0).abs() < 1e-9);
        let x = Point3::new(10.0, 5.0, -20.0);
        let px = cam.project(&x).unwrap();
        // A point to the patient's left (+x) lands at a smaller column.
        assert!(cam.project(&Point3::new(20.0, 5.0, -20.0)).unwrap().x < px.x);
        // The pixel's ray passes through the point.
        let (o, d) = cam.ray_through_pixel(px.x, px.y);
        assert!(((x - o).normalize() - d.normalize()).norm() < 1e-9);
        for scale in [1.0, -2.0] {
            let back = Camera::from_projection_matrix(
                &(cam.projection_matrix() * scale),
                100,
                90,
                [1.2, 1.2],
            )
            .unwrap();
            assert!(back.is_mirrored());
            assert!((back.source_in_world() - cam.source_in_world()).norm() < 1e-6);
            assert!((back.project(&x).unwrap() - px).norm() < 1e-9);
            let coarse = back.downsampled().unwrap();
            let c = coarse.project(&x).unwrap();
            assert!((c.x - ((px.x + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        }
    }

    #[test]
    fn singular_projection_matrices_are_refused() {
        let p = Matrix3x4::new(1.0, 2.0, 3.0, 4.0, 2.0, 4.0, 6.0, 8.0, 0.0, 0.0, 1.0, 1.0);
        let e = Camera::from_projection_matrix(&p, 10, 10, [1.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("non-singular"), "{e}");
        let e = CArm::new(900.0, 800.0, 10, 10, 1.0).camera().unwrap_err();
        assert!(e.to_string().contains("sdd_mm"), "{e}");
    }

    #[test]
    fn a_projection_matrix_is_the_same_camera_at_any_scale() {
        let cam = reference_ap();
        let p = cam.projection_matrix();
        let x = Point3::new(23.0, 11.0, -40.0);
        let want = cam.project(&x).unwrap();
        // 1e200 times P overflowed the singularity test's cube of its norm; -1e-200 times
        // underflowed it.
        for scale in [1e200, -1e-200, 3.0] {
            let back = Camera::from_projection_matrix(&(p * scale), 256, 256, [1.0, 1.0]).unwrap();
            assert!(
                (back.project(&x).unwrap() - want).norm() < 1e-6,
                "scale {scale}"
            );
            assert!((back.source_in_world() - cam.source_in_world()).norm() < 1e-6);
        }
    }

    #[test]
    fn downsampled_camera_keeps_pixel_centres_consistent() {
        let cam = reference_ap();
        let coarse = cam.downsampled().unwrap();
        let x = Point3::new(23.0, 11.0, -40.0);
        let (f, c) = (cam.project(&x).unwrap(), coarse.project(&x).unwrap());
        assert!((c.x - ((f.x + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        assert!((c.y - ((f.y + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        assert!((coarse.sdd_mm() - 1020.0).abs() < 1e-9);
    }
}
