//! A CT region of interest: which voxels project into the DRRs. Rigid anatomy (one vertebra,
//! the pelvis) is registered without the soft tissue that moves around it and without the
//! couch, by setting the attenuation outside the region to zero.

use nalgebra::{Point3, Vector3};

use crate::error::{Error, Result};
use crate::volume::Volume;

/// Which voxels of a CT project.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum RegionOfInterest {
    /// Voxels whose centres lie in an axis-aligned box of the CT frame (the CT file's LPS
    /// coordinates, mm), corners included.
    Box {
        /// The lowest corner, mm.
        min_mm: [f64; 3],
        /// The highest corner, mm.
        max_mm: [f64; 3],
    },
    /// Voxels where a label map (a segmentation, on any grid in the same CT frame, looked up
    /// at the nearest label voxel) holds `label`, or any non-zero value when `label` is
    /// `None`; outside the label map's grid nothing is kept.
    Labels {
        /// The label map.
        map: Volume<f32>,
        /// The label to keep; `None`: every non-zero one.
        label: Option<f32>,
    },
}

impl RegionOfInterest {
    /// Check the box: finite corners with `min <= max` on every axis.
    pub fn validate(&self) -> Result<()> {
        if let RegionOfInterest::Box { min_mm, max_mm } = self {
            for axis in 0..3 {
                let (lo, hi) = (min_mm[axis], max_mm[axis]);
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(Error::invalid(
                        format!("region of interest box, axis {axis}"),
                        "finite corners with min <= max (mm)",
                        (lo, hi),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Whether the voxel centre `p` (CT frame, mm) is kept.
    fn keeps(&self, p: &Point3<f64>) -> bool {
        match self {
            RegionOfInterest::Box { min_mm, max_mm } => {
                (0..3).all(|a| p[a] >= min_mm[a] && p[a] <= max_mm[a])
            }
            RegionOfInterest::Labels { map, label } => {
                let index = map.grid.index_from_ct() * p.to_homogeneous();
                let ijk: Vec<i64> = (0..3).map(|a| index[a].round() as i64).collect();
                let dims = map.grid.dims;
                if (0..3).any(|a| ijk[a] < 0 || ijk[a] >= dims[a] as i64) {
                    return false;
                }
                let v = map.get(ijk[0] as usize, ijk[1] as usize, ijk[2] as usize);
                match label {
                    Some(l) => v == *l,
                    None => v != 0.0,
                }
            }
        }
    }

    /// `volume` with every voxel outside the region set to 0 (same grid, so poses and the
    /// placement are unchanged). Fails when the region keeps no voxel with a value.
    pub fn apply(&self, volume: &Volume<f32>) -> Result<Volume<f32>> {
        self.validate()?;
        let g = &volume.grid;
        let [nx, ny, _] = g.dims;
        let mut kept = 0usize;
        let data: Vec<f32> = volume
            .data
            .iter()
            .enumerate()
            .map(|(n, &v)| {
                let (i, j, k) = (n % nx, (n / nx) % ny, n / (nx * ny));
                let p = g.point_from_index(&Vector3::new(i as f64, j as f64, k as f64));
                if self.keeps(&p) {
                    kept += usize::from(v != 0.0);
                    v
                } else {
                    0.0
                }
            })
            .collect();
        if kept == 0 {
            return Err(Error::invalid(
                "region of interest",
                "a region that keeps some of the CT",
                "no voxel with a value",
            ));
        }
        Volume::new(g.clone(), data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CArm, Pose};
    use crate::grid::Grid3;
    use crate::phantom::{head_phantom, PhantomOptions};
    use crate::render::{render, DrrValue, RayMarcher};
    use nalgebra::Matrix3;

    #[test]
    fn a_box_keeps_its_voxels_and_a_label_map_on_another_grid_agrees() {
        let volume = head_phantom(&PhantomOptions {
            seed: 1,
            dims: [24; 3],
            voxel_mm: 8.0,
        })
        .unwrap();
        let c = volume.grid.centre_in_ct();
        let roi = RegionOfInterest::Box {
            min_mm: [c.x - 20.0, c.y - 20.0, c.z - 20.0],
            max_mm: [c.x + 20.0, c.y + 20.0, c.z + 20.0],
        };
        let boxed = roi.apply(&volume).unwrap();
        // A naive reference: every voxel centre tested by hand.
        for n in 0..volume.data.len() {
            let (i, j, k) = (n % 24, (n / 24) % 24, n / 576);
            let p = volume
                .grid
                .point_from_index(&Vector3::new(i as f64, j as f64, k as f64));
            let inside = (p - c).abs().max() <= 20.0;
            assert_eq!(boxed.data[n], if inside { volume.data[n] } else { 0.0 });
        }
        // The DRR through the box's projection keeps the centre and loses the skull's edge.
        let cam = CArm::reference(40, 40, 6.0).camera().unwrap();
        let pose = Pose::new([0.0; 6], c).world_from_ct();
        let full = render(
            &RayMarcher::new(&volume, None).unwrap(),
            &cam,
            &pose,
            DrrValue::LineIntegral,
        );
        let only = render(
            &RayMarcher::new(&boxed, None).unwrap(),
            &cam,
            &pose,
            DrrValue::LineIntegral,
        );
        // Pixel 5 of a row passes 73 mm from the centre: outside the box, inside the skull
        // (Siddon's exact line integral there is 0.61).
        assert!(only.get(20, 20) > 0.0 && only.get(20, 20) < full.get(20, 20));
        assert_eq!(only.get(5, 20), 0.0);
        assert!(full.get(5, 20) > 0.1);

        // The same box as a label map (label 3) on a finer grid of 4 mm voxels.
        let grid = Grid3::new(
            [60; 3],
            Vector3::repeat(4.0),
            volume.grid.origin_mm - Vector3::repeat(20.0),
            Matrix3::identity(),
        )
        .unwrap();
        let labels: Vec<f32> = (0..grid.len())
            .map(|n| {
                let (i, j, k) = (n % 60, (n / 60) % 60, n / 3600);
                let p = grid.point_from_index(&Vector3::new(i as f64, j as f64, k as f64));
                if (p - c).abs().max() <= 20.0 {
                    3.0
                } else {
                    1.0
                }
            })
            .collect();
        let map = Volume::new(grid, labels).unwrap();
        let by_label = RegionOfInterest::Labels {
            map: map.clone(),
            label: Some(3.0),
        }
        .apply(&volume)
        .unwrap();
        let differ = by_label
            .data
            .iter()
            .zip(&boxed.data)
            .filter(|(a, b)| a != b)
            .count();
        // Nearest-label lookup may differ only on the box's boundary voxels.
        assert!(differ < volume.data.len() / 50, "{differ}");
        // Every non-zero label (1 and 3) keeps the whole head.
        let all = RegionOfInterest::Labels { map, label: None }
            .apply(&volume)
            .unwrap();
        assert_eq!(all.data, volume.data);
    }

    #[test]
    fn an_empty_or_inverted_region_is_refused() {
        let volume = head_phantom(&PhantomOptions {
            seed: 1,
            dims: [16; 3],
            voxel_mm: 8.0,
        })
        .unwrap();
        let far = RegionOfInterest::Box {
            min_mm: [1e4; 3],
            max_mm: [2e4; 3],
        };
        assert!(far
            .apply(&volume)
            .unwrap_err()
            .to_string()
            .contains("region"));
        let inverted = RegionOfInterest::Box {
            min_mm: [0.0, 5.0, 0.0],
            max_mm: [1.0, 1.0, 1.0],
        };
        assert!(inverted
            .validate()
            .unwrap_err()
            .to_string()
            .contains("axis 1"));
    }
}
