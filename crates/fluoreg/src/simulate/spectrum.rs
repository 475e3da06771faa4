//! Photon energies: the materials' mass attenuation coefficients and the tube's spectrum.
//!
//! Mass attenuation coefficients `mu/rho` (cm^2/g, coherent scattering included) are NIST's
//! tabulation (J. H. Hubbell and S. M. Seltzer, "Tables of X-Ray Mass Attenuation Coefficients
//! and Mass Energy-Absorption Coefficients", NISTIR 5632, NIST Standard Reference Database
//! 126, 1996/2004), for water, soft tissue and cortical bone (compositions of ICRU Report 44)
//! and aluminium, at the table's energies from 10 to 150 keV; between them the logarithm of
//! `mu/rho` is interpolated linearly in the logarithm of the energy (the tables' own
//! recommendation away from absorption edges, none of which lie in 10-150 keV for these
//! materials).
//!
//! The spectrum is Kramers' law for a thick tungsten target (H. A. Kramers, Phil. Mag. 46,
//! 836, 1923): photons per keV `Phi(E) ~ (kVp - E) / E` for `E < kVp`, hardened by the tube's
//! aluminium filtration `exp(-(mu/rho)_Al(E) rho_Al t)`. Tungsten's characteristic lines
//! (58-69 keV) are left out: they matter for dosimetry more than for image contrast.

/// The table's energies, keV.
const ENERGIES_KEV: [f64; 10] = [10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0, 150.0];

/// A material of the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Material {
    /// Liquid water (the tests' reference material).
    #[cfg(test)]
    Water,
    /// Soft tissue (ICRU-44), density 1.06 g/cm^3.
    SoftTissue,
    /// Cortical bone (ICRU-44), density 1.92 g/cm^3.
    CorticalBone,
    /// Aluminium, the tube's filter, density 2.699 g/cm^3.
    Aluminium,
}

impl Material {
    /// `mu/rho` at the table's energies, cm^2/g (NISTIR 5632, Table 4 and, for aluminium,
    /// Table 3).
    fn table(self) -> [f64; 10] {
        match self {
            #[cfg(test)]
            Material::Water => [
                5.329, 1.673, 0.8096, 0.3756, 0.2683, 0.2269, 0.2059, 0.1837, 0.1707, 0.1505,
            ],
            Material::SoftTissue => [
                5.379, 1.700, 0.8245, 0.3803, 0.2688, 0.2265, 0.2048, 0.1823, 0.1693, 0.1492,
            ],
            Material::CorticalBone => [
                28.51, 9.032, 4.001, 1.331, 0.6655, 0.4242, 0.3148, 0.2229, 0.1855, 0.1480,
            ],
            Material::Aluminium => [
                26.23, 7.955, 3.441, 1.128, 0.5685, 0.3681, 0.2778, 0.2018, 0.1704, 0.1378,
            ],
        }
    }

    /// Density, g/cm^3.
    pub fn density(self) -> f64 {
        match self {
            #[cfg(test)]
            Material::Water => 1.0,
            Material::SoftTissue => 1.06,
            Material::CorticalBone => 1.92,
            Material::Aluminium => 2.699,
        }
    }

    /// `mu/rho` at `energy_kev` (clamped to 10..150 keV), cm^2/g: log-log interpolation of
    /// the table.
    pub fn mass_attenuation(self, energy_kev: f64) -> f64 {
        let table = self.table();
        let e = energy_kev.clamp(ENERGIES_KEV[0], ENERGIES_KEV[9]);
        let i = ENERGIES_KEV.windows(2).position(|w| e <= w[1]).unwrap_or(8);
        let (e0, e1) = (ENERGIES_KEV[i], ENERGIES_KEV[i + 1]);
        let t = (e / e0).ln() / (e1 / e0).ln();
        (table[i].ln() * (1.0 - t) + table[i + 1].ln() * t).exp()
    }
}

/// The energy a CT's attenuation values are taken to hold, keV: the effective energy of a
/// 120 kVp CT beam, about 70 keV (where water's `mu` is 0.0194 /mm, close to fluoreg's
/// default `mu_water` of 0.02 /mm).
pub const CT_EFFECTIVE_KEV: f64 = 70.0;

/// A polychromatic beam as an energy-integrating detector sees it: energy bins of 1 keV
/// from 10 keV to the peak, each with its weight `Phi(E) E` (photons times their energy,
/// what an energy-integrating detector adds up), normalised to sum to 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Spectrum {
    /// Bin centres, keV.
    pub energies_kev: Vec<f64>,
    /// Detected-energy weights, summing to 1.
    pub weights: Vec<f64>,
    /// Photons per bin, normalised to sum to 1 (for the quantum noise).
    pub photon_fractions: Vec<f64>,
}

impl Spectrum {
    /// Kramers' spectrum of a tube at `kvp` (20..200 kV) through `filtration_mm_al` of
    /// aluminium.
    pub fn kramers(kvp: f64, filtration_mm_al: f64) -> Self {
        let al = Material::Aluminium;
        let mut energies_kev = Vec::new();
        let mut photons = Vec::new();
        let mut e = 10.5;
        while e < kvp {
            let filter = (-al.mass_attenuation(e) * al.density() * filtration_mm_al / 10.0).exp();
            energies_kev.push(e);
            photons.push((kvp - e) / e * filter);
            e += 1.0;
        }
        if photons.is_empty() {
            energies_kev.push(kvp.max(10.0));
            photons.push(1.0);
        }
        let energy: Vec<f64> = photons
            .iter()
            .zip(&energies_kev)
            .map(|(p, e)| p * e)
            .collect();
        let (sp, se): (f64, f64) = (photons.iter().sum(), energy.iter().sum());
        Self {
            weights: energy.iter().map(|v| v / se).collect(),
            photon_fractions: photons.iter().map(|v| v / sp).collect(),
            energies_kev,
        }
    }

    /// The mean energy of the detected signal, keV.
    #[cfg(test)]
    pub fn mean_detected_kev(&self) -> f64 {
        self.weights
            .iter()
            .zip(&self.energies_kev)
            .map(|(w, e)| w * e)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tables_are_hit_exactly_and_interpolated_monotonically() {
        assert!((Material::Water.mass_attenuation(40.0) - 0.2683).abs() < 1e-12);
        assert!((Material::CorticalBone.mass_attenuation(60.0) - 0.3148).abs() < 1e-12);
        // Log-log interpolation: between the 50 and 60 keV values, decreasing.
        let b55 = Material::CorticalBone.mass_attenuation(55.0);
        assert!(b55 < 0.4242 && b55 > 0.3148, "{b55}");
        // Water at the CT's effective energy is about fluoreg's mu_water (0.02 /mm).
        let mu70 = Material::Water.mass_attenuation(CT_EFFECTIVE_KEV) / 10.0;
        assert!((mu70 - 0.0194).abs() < 5e-4, "{mu70}");
    }

    #[test]
    fn filtration_hardens_the_beam_and_the_peak_bounds_it() {
        let soft = Spectrum::kramers(80.0, 0.0);
        let hard = Spectrum::kramers(80.0, 5.0);
        assert!(hard.mean_detected_kev() > soft.mean_detected_kev() + 3.0);
        assert!(soft.energies_kev.iter().all(|&e| e < 80.0));
        assert!((soft.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // A higher peak voltage gives a harder beam.
        assert!(
            Spectrum::kramers(120.0, 2.5).mean_detected_kev()
                > Spectrum::kramers(60.0, 2.5).mean_detected_kev() + 10.0
        );
    }
}
