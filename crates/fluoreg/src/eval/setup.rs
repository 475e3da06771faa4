//! Study set-ups on the built-in phantom or any volume: seeded two-view cases that every
//! optimiser and setting sees identically (the experiments' protocols are
//! [`super::experiment::Protocol`]).

use rand::Rng;

use crate::error::Result;
use crate::eval::{random_offset, simulate_views};
use crate::geometry::{CArm, Camera, Pose, REFERENCE_SDD_MM, REFERENCE_SID_MM};
use crate::phantom::{head_phantom, PhantomOptions};
use crate::register::View;
use crate::render::{DrrValue, RayMarcher};
use crate::simulate::{XraySettings, XraySimulator};
use crate::volume::Volume;
use crate::xray_mask::find_exclusions;

/// A phantom and a pair of orthogonal views (AP and lateral, the reference C-arm, `CArm::reference`).
pub struct TwoViewSetup {
    /// The volume (mu, 1/mm), centred on the CT origin.
    pub volume: Volume<f32>,
    /// The renderer that makes DRR targets.
    pub renderer: RayMarcher,
    /// `("ap", camera)`, `("lateral", camera)`.
    pub cameras: Vec<(String, Camera)>,
    /// With a simulator, targets are realistic radiographs ([`TwoViewSetup::realistic`])
    /// instead of DRRs with uniform noise.
    pub simulator: Option<XraySimulator>,
}

/// One case: the true pose, the start, and the targets.
pub struct TwoViewCase {
    /// The pose the targets were rendered at.
    pub truth: Pose,
    /// Where registration starts (the identity).
    pub start: Pose,
    /// AP and lateral targets, with noise.
    pub views: Vec<View>,
}

pub use crate::geometry::placement::centred_on_origin;

impl TwoViewSetup {
    /// A phantom of `dims^3` voxels of `voxel_mm` and `detector_px^2` views of `pixel_mm`.
    pub fn new(dims: usize, voxel_mm: f64, detector_px: usize, pixel_mm: f64) -> Result<Self> {
        let volume = head_phantom(&PhantomOptions {
            seed: 0,
            dims: [dims; 3],
            voxel_mm,
        })?;
        Self::from_volume(
            volume,
            REFERENCE_SID_MM,
            REFERENCE_SDD_MM,
            detector_px,
            pixel_mm,
        )
    }

    /// Any volume (mu, 1/mm) and an AP + lateral pair of C-arm views with the source
    /// `sid_mm` from the isocentre and the detector `sdd_mm` from the source. The identity
    /// pose puts the CT origin on the isocentre, so a volume should be centred on its CT
    /// origin first (see [`centred_on_origin`]).
    pub fn from_volume(
        volume: Volume<f32>,
        sid_mm: f64,
        sdd_mm: f64,
        detector_px: usize,
        pixel_mm: f64,
    ) -> Result<Self> {
        let renderer = RayMarcher::new(&volume, None)?;
        let cameras = [("ap", 0.0), ("lateral", 90.0)]
            .into_iter()
            .map(|(name, primary)| {
                let carm = CArm::new(sid_mm, sdd_mm, detector_px, detector_px, pixel_mm)
                    .with_angles(primary, 0.0);
                Ok((name.to_string(), carm.camera()?))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            volume,
            renderer,
            cameras,
            simulator: None,
        })
    }

    /// The same setup with realistic targets: radiographs simulated with `settings` (the
    /// volume's HU taken with `mu_water`), each masked by what
    /// [`crate::xray_mask::find_exclusions`] finds in its pixels (as a user's tools would),
    /// of the intensity model the settings' output is. Uniform noise is then not added.
    pub fn realistic(mut self, mu_water: f64, settings: &XraySettings) -> Result<Self> {
        self.simulator = Some(XraySimulator::new(&self.volume, mu_water, settings)?);
        Ok(self)
    }

    /// Every camera's target at the pose `truth`: a realistic radiograph with the setup's
    /// simulator, else a DRR with uniform noise of `noise_fraction` of its range.
    pub fn targets(
        &self,
        cameras: &[(String, Camera)],
        truth: &Pose,
        noise_fraction: f64,
        rng: &mut impl Rng,
    ) -> Vec<View> {
        let Some(simulator) = &self.simulator else {
            return simulate_views(
                &self.renderer,
                cameras,
                truth,
                noise_fraction,
                DrrValue::LineIntegral,
                rng,
            );
        };
        cameras
            .iter()
            .map(|(name, camera)| {
                let x = simulator.simulate(camera, &truth.world_from_ct(), rng);
                let found = find_exclusions(&x.image);
                View::new(name.clone(), camera.clone(), x.image)
                    .with_mask(found.mask)
                    .with_intensity(x.model)
            })
            .collect()
    }

    /// The small setup of the studies: 64^3 voxels of 3 mm, 80 x 80 px of 3.2 mm (two pyramid
    /// levels are right for it).
    pub fn small() -> Result<Self> {
        Self::new(64, 3.0, 80, 3.2)
    }

    /// The targets of every camera at the pose `truth` ([`TwoViewSetup::targets`]).
    pub fn views_at(&self, truth: &Pose, noise_fraction: f64, rng: &mut impl Rng) -> Vec<View> {
        self.targets(&self.cameras, truth, noise_fraction, rng)
    }

    /// A seeded case: a random offset (up to `max_translation_mm`, `max_rotation_deg`) from
    /// the identity, targets with uniform noise of `noise_fraction` of their range.
    pub fn case(
        &self,
        rng: &mut impl Rng,
        max_translation_mm: f64,
        max_rotation_deg: f64,
        noise_fraction: f64,
    ) -> TwoViewCase {
        let centre = self.volume.grid.centre_in_ct();
        let truth = Pose::new(
            random_offset(rng, max_translation_mm, max_rotation_deg),
            centre,
        );
        let views = self.views_at(&truth, noise_fraction, rng);
        TwoViewCase {
            truth,
            start: Pose::new([0.0; 6], centre),
            views,
        }
    }
}
