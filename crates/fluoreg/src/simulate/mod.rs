//! A realistic X-ray simulator on the CPU: what a radiograph of a CT looks like, beyond a DRR.
//!
//! The chain, each stage with its model and source:
//!
//! 1. **Materials** (`split_materials`): the CT's attenuation (1/mm, at the CT's effective
//!    energy [`CT_EFFECTIVE_KEV`]) is shared between soft tissue and cortical bone by a bone
//!    volume fraction rising linearly from 0 at [`XraySettings::bone_start_hu`] to 1 at
//!    [`XraySettings::bone_full_hu`] (the two-material split of DeepDRR, Unberath et al.,
//!    MICCAI 2018, with a soft transition instead of a threshold). Each part is projected
//!    (a DRR per material), so that the path through each material is known per pixel.
//! 2. **A polychromatic beam** ([`Spectrum::kramers`]: Kramers' law, aluminium filtration) and
//!    **an energy-integrating detector**: `P = sum_E w(E) exp(-sum_m L_m (mu/rho)_m(E) /
//!    (mu/rho)_m(E_ct))`, `w(E)` photons times energy (NIST mass attenuation coefficients,
//!    [`Material`]). Beam hardening follows: bone's contrast falls with the energy and thick
//!    paths are less dark than a monochromatic DRR says.
//! 3. **Scatter**, by the convolution model (L. A. Love and R. A. Kruger, Med. Phys. 14(2),
//!    178, 1987): `S = k (G_sigma * P)`, a wide Gaussian of the primary, `k` set so that the
//!    scatter-to-primary ratio over the patient's pixels (primary below 95 % of the open
//!    beam) is [`XraySettings::scatter_to_primary`].
//! 4. **Quantum noise**: counts `N ~ Poisson(N0 (P + S))` with `N0` the open-beam photons per
//!    pixel ([`XraySettings::photons_per_pixel`], the dose); the energy weighting of an
//!    integrating detector's noise (Swank factor) is left out.
//! 5. **Detector blur**: a Gaussian of [`XraySettings::blur_sigma_px`] (the scintillator's
//!    light spread), after the noise, so the noise is correlated as on a real panel.
//! 6. **The log** `ln(N0 / N)` and **the vendor's processing**: unsharp masking `y = x +
//!    a (x - G_s * x)` ([`XraySettings::unsharp_strength`], [`XraySettings::unsharp_sigma_mm`])
//!    and a display LUT ([`DisplayLut`]) over the 1st..99th percentiles of the field, bone
//!    white, quantised to 16 bits.
//! 7. **Collimation** (a border of [`XraySettings::collimation`] of each side: 0 counts in a
//!    raw image, white in a processed one) and **a burned-in marker** (a saturated "L" inside
//!    the field, as lead markers and annotations are).
//!
//! What the image holds is [`XraySettings::output`]: detector counts (`raw`), the log
//! (`line-integral`) or the display image (`processed`), the three intensity models of
//! [`IntensityModel`].

mod processing;
mod spectrum;

pub use spectrum::{Material, Spectrum, CT_EFFECTIVE_KEV};

use nalgebra::Isometry3;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::metric::Mask;
use crate::register::IntensityModel;
use crate::render::{render, DrrValue, RayMarcher};
use crate::volume::{Image2, Volume};

crate::closed_choice! {
    /// A display look-up table of the simulator's processing (a closed choice). Each maps the
    /// field's 1st..99th percentiles of the unsharp-masked log image `x` to `t` in `[0, 1]`,
    /// clamped, then:
    #[non_exhaustive]
    pub enum DisplayLut as "display LUT" {
        /// `t`: a linear window.
        Linear = "linear",
        /// `(s(t) - s(0)) / (s(1) - s(0))` with `s(t) = 1 / (1 + exp(-8 (t - 0.5)))`: the
        /// S-curve of film and most vendors' default tone scales.
        Sigmoid = "sigmoid",
        /// `t^0.5`: a gamma that brightens the soft tissue.
        Gamma = "gamma",
    }
}

/// The simulator's settings. Every field is validated by [`XraySettings::validate`]; the
/// defaults describe a processed chest or spine radiograph at 80 kVp.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XraySettings {
    /// Tube peak voltage, kV (40..150). Default 80.
    pub kvp: f64,
    /// Aluminium filtration, mm (0..20). Default 2.5 (the usual minimum total filtration).
    pub filtration_mm_al: f64,
    /// Bone fraction starts above this HU. Default 100.
    pub bone_start_hu: f64,
    /// All bone at and above this HU. Default 1500.
    pub bone_full_hu: f64,
    /// Scatter-to-primary ratio over the patient (0..10). Default 0.5.
    pub scatter_to_primary: f64,
    /// Width (sigma) of the scatter kernel at the detector, mm (1..1000). Default 40.
    pub scatter_sigma_mm: f64,
    /// Open-beam photons per pixel, the dose (1..1e9). Default 1e4.
    pub photons_per_pixel: f64,
    /// Detector blur (sigma), pixels (0..20). Default 0.7.
    pub blur_sigma_px: f64,
    /// Unsharp-mask strength `a` (0..10; 0: none). Default 1.
    pub unsharp_strength: f64,
    /// Unsharp-mask width (sigma), mm at the detector (0.5..500). Default 15.
    pub unsharp_sigma_mm: f64,
    /// Display LUT. Default sigmoid.
    pub lut: DisplayLut,
    /// Collimated border, fraction of each side (0..0.4). Default 0.06.
    pub collimation: f64,
    /// A burned-in marker. Default true.
    pub marker: bool,
    /// What the image holds. Default `processed`.
    pub output: IntensityModel,
}

impl Default for XraySettings {
    fn default() -> Self {
        Self {
            kvp: 80.0,
            filtration_mm_al: 2.5,
            bone_start_hu: 100.0,
            bone_full_hu: 1500.0,
            scatter_to_primary: 0.5,
            scatter_sigma_mm: 40.0,
            photons_per_pixel: 1e4,
            blur_sigma_px: 0.7,
            unsharp_strength: 1.0,
            unsharp_sigma_mm: 15.0,
            lut: DisplayLut::Sigmoid,
            collimation: 0.06,
            marker: true,
            output: IntensityModel::Processed,
        }
    }
}

impl XraySettings {
    /// Check every value against its stated range; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let ranges = [
            ("kvp", self.kvp, 40.0, 150.0),
            ("filtration_mm_al", self.filtration_mm_al, 0.0, 20.0),
            ("bone_start_hu", self.bone_start_hu, -1000.0, 3000.0),
            ("bone_full_hu", self.bone_full_hu, -1000.0, 5000.0),
            ("scatter_to_primary", self.scatter_to_primary, 0.0, 10.0),
            ("scatter_sigma_mm", self.scatter_sigma_mm, 1.0, 1000.0),
            ("photons_per_pixel", self.photons_per_pixel, 1.0, 1e9),
            ("blur_sigma_px", self.blur_sigma_px, 0.0, 20.0),
            ("unsharp_strength", self.unsharp_strength, 0.0, 10.0),
            ("unsharp_sigma_mm", self.unsharp_sigma_mm, 0.5, 500.0),
            ("collimation", self.collimation, 0.0, 0.4),
        ];
        for (field, value, lo, hi) in ranges {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(Error::invalid(
                    field,
                    format!("a value in [{lo}, {hi}]"),
                    value,
                ));
            }
        }
        if self.bone_full_hu <= self.bone_start_hu {
            return Err(Error::invalid(
                "bone_full_hu",
                format!("more than bone_start_hu = {}", self.bone_start_hu),
                self.bone_full_hu,
            ));
        }
        Ok(())
    }
}

/// One simulated radiograph.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct SimulatedXray {
    /// The image, as [`XraySettings::output`] says (counts, the log, or 0..65535 display
    /// values).
    pub image: Image2<f32>,
    /// `true` on the pixels that show the patient: inside the collimation, off the marker.
    pub field: Mask,
    /// What the settings made of it.
    pub model: IntensityModel,
}

/// A CT made ready to simulate radiographs of: one renderer per material.
pub struct XraySimulator {
    soft: RayMarcher,
    bone: RayMarcher,
    spectrum: Spectrum,
    /// Per energy bin, `(mu/rho)(E) / (mu/rho)(E_ct)` of soft tissue and of bone.
    ratios: Vec<[f64; 2]>,
    settings: XraySettings,
}

impl XraySimulator {
    /// Prepare `volume` (mu, 1/mm, at the CT's effective energy; `mu_water` gives the HU) for
    /// simulation with `settings`. Fails on invalid settings or a volume the renderer refuses.
    pub fn new(volume: &Volume<f32>, mu_water: f64, settings: &XraySettings) -> Result<Self> {
        settings.validate()?;
        if !(mu_water.is_finite() && mu_water > 0.0) {
            return Err(Error::invalid("mu_water", "a finite value > 0", mu_water));
        }
        let (soft, bone) = split_materials(volume, mu_water, settings)?;
        let spectrum = Spectrum::kramers(settings.kvp, settings.filtration_mm_al);
        let reference = |m: Material| m.mass_attenuation(CT_EFFECTIVE_KEV);
        let ratios = spectrum
            .energies_kev
            .iter()
            .map(|&e| {
                [
                    Material::SoftTissue.mass_attenuation(e) / reference(Material::SoftTissue),
                    Material::CorticalBone.mass_attenuation(e) / reference(Material::CorticalBone),
                ]
            })
            .collect();
        Ok(Self {
            soft: RayMarcher::new(&soft, None)?,
            bone: RayMarcher::new(&bone, None)?,
            spectrum,
            ratios,
            settings: settings.clone(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &XraySettings {
        &self.settings
    }

    /// The primary beam's transmitted fraction (0..1 of the open beam) per pixel of `camera`
    /// with the CT at `world_from_ct`: stage 2 of the chain.
    pub fn primary(&self, camera: &Camera, world_from_ct: &Isometry3<f64>) -> Image2<f32> {
        let soft = render(&self.soft, camera, world_from_ct, DrrValue::LineIntegral);
        let bone = render(&self.bone, camera, world_from_ct, DrrValue::LineIntegral);
        soft.zip_map(&bone, |ls, lb| {
            self.spectrum
                .weights
                .iter()
                .zip(&self.ratios)
                .map(|(w, [rs, rb])| w * (-(ls as f64 * rs + lb as f64 * rb)).exp())
                .sum::<f64>() as f32
        })
    }

    /// A radiograph through `camera` with the CT at `world_from_ct`, noise drawn from `rng`.
    pub fn simulate(
        &self,
        camera: &Camera,
        world_from_ct: &Isometry3<f64>,
        rng: &mut impl Rng,
    ) -> SimulatedXray {
        let s = &self.settings;
        let pixel_mm = camera.pixel_spacing_mm();
        let pixel_mm = 0.5 * (pixel_mm[0] + pixel_mm[1]);
        let field =
            processing::field_mask(camera.width(), camera.height(), s.collimation, s.marker);
        // The blades stop the beam before the patient: only the exposed field scatters.
        let mut primary = self.primary(camera, world_from_ct);
        for (p, &inside) in primary.data.iter_mut().zip(&field.collimated.data) {
            if !inside {
                *p = 0.0;
            }
        }
        let total = processing::add_scatter(
            &primary,
            s.scatter_to_primary,
            s.scatter_sigma_mm / pixel_mm,
        );
        let counts = processing::detect(
            &total,
            &field.collimated,
            s.photons_per_pixel,
            s.blur_sigma_px,
            rng,
        );
        let image = match s.output {
            IntensityModel::Raw => counts,
            IntensityModel::LineIntegral => processing::log_image(&counts, s.photons_per_pixel),
            IntensityModel::Processed => processing::display(
                &processing::log_image(&counts, s.photons_per_pixel),
                &field,
                s.unsharp_strength,
                s.unsharp_sigma_mm / pixel_mm,
                s.lut,
            ),
        };
        SimulatedXray {
            image,
            field: field.patient,
            model: s.output,
        }
    }
}

/// The soft-tissue and bone parts of a CT's attenuation: bone volume fraction `f = clamp((HU -
/// start) / (full - start), 0, 1)`, `mu_bone = f mu`, `mu_soft = (1 - f) mu`, with `HU =
/// 1000 (mu / mu_water - 1)`.
fn split_materials(
    volume: &Volume<f32>,
    mu_water: f64,
    settings: &XraySettings,
) -> Result<(Volume<f32>, Volume<f32>)> {
    volume.check_finite()?;
    let (start, full) = (settings.bone_start_hu, settings.bone_full_hu);
    let fraction = |mu: f32| {
        let hu = 1000.0 * (mu as f64 / mu_water - 1.0);
        ((hu - start) / (full - start)).clamp(0.0, 1.0) as f32
    };
    let bone: Vec<f32> = volume
        .data
        .iter()
        .map(|&mu| fraction(mu) * mu.max(0.0))
        .collect();
    let soft: Vec<f32> = volume
        .data
        .iter()
        .zip(&bone)
        .map(|(&mu, &b)| mu.max(0.0) - b)
        .collect();
    Ok((
        Volume::new(volume.grid.clone(), soft)?,
        Volume::new(volume.grid.clone(), bone)?,
    ))
}

#[cfg(test)]
mod tests;
