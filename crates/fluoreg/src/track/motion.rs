//! Known motions of a sequence, for simulated fluoroscopy (`fluoreg simulate --motion`) and
//! the tracker's tests: irregular breathing, a slow drift and sudden jumps, as translations
//! of the CT in the world over time.

use rand::{Rng, SeedableRng};

/// Breathing along one world direction: the shape of Lujan et al. ("A method for
/// incorporating organ motion due to breathing into 3D dose calculations", Med. Phys. 26(5),
/// 1999), `z(t) = A (1 - cos^4(pi phi(t)))` with `phi` the phase within the cycle (0 at
/// exhale, where most of the cycle is spent; `A` at inhale). Irregular breathing: cycle `i`
/// has period `T (1 + e u_i)` and peak-to-peak `A (1 + e v_i)`, `u_i, v_i` uniform in
/// `[-1, 1]` from ChaCha8 seeded with the motion's seed.
#[derive(Clone, Debug, PartialEq)]
pub struct BreathingMotion {
    /// `A`, mm (peak to peak).
    pub peak_to_peak_mm: f64,
    /// `T`, seconds.
    pub period_s: f64,
    /// `e`, in `[0, 0.9]` (0: regular breathing).
    pub irregularity: f64,
    /// The world direction of the motion (normalised when used; default the world's z,
    /// superior with the CT in its own orientation).
    pub direction: [f64; 3],
}

/// A sequence's motion: the CT translated in the world by breathing, a constant drift and
/// sudden jumps (each added from its time on), from the pose at time 0.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SequenceMotion {
    /// Breathing, if any.
    pub breathing: Option<BreathingMotion>,
    /// A constant velocity, mm/s (world axes).
    pub drift_mm_per_s: [f64; 3],
    /// Sudden shifts: at time `.0` (s) the CT moves by `.1` (mm, world axes) and stays.
    pub jumps: Vec<(f64, [f64; 3])>,
    /// The seed of the irregular breathing.
    pub seed: u64,
}

impl BreathingMotion {
    /// The displacement at `t` seconds (mm along the direction), cycle lengths and amplitudes
    /// drawn in order from `seed`.
    pub fn displacement_mm(&self, t: f64, seed: u64) -> f64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let e = self.irregularity.clamp(0.0, 0.9);
        let mut cycle_start = 0.0;
        let draw = |rng: &mut rand_chacha::ChaCha8Rng| {
            let u: f64 = rng.gen_range(-1.0..=1.0);
            let v: f64 = rng.gen_range(-1.0..=1.0);
            (
                self.period_s * (1.0 + e * u),
                self.peak_to_peak_mm * (1.0 + e * v),
            )
        };
        let t = t.max(0.0);
        loop {
            let (period, amplitude) = draw(&mut rng);
            if t < cycle_start + period {
                let phase = (t - cycle_start) / period;
                return amplitude * (1.0 - (std::f64::consts::PI * phase).cos().powi(4));
            }
            cycle_start += period;
        }
    }
}

impl SequenceMotion {
    /// The CT's translation at `t` seconds, world mm.
    pub fn translation_mm(&self, t: f64) -> [f64; 3] {
        let mut out: [f64; 3] = std::array::from_fn(|i| self.drift_mm_per_s[i] * t);
        if let Some(b) = &self.breathing {
            let d = b.direction;
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let z = b.displacement_mm(t, self.seed);
            if norm > 0.0 {
                for i in 0..3 {
                    out[i] += z * d[i] / norm;
                }
            }
        }
        for (at, shift) in &self.jumps {
            if t >= *at {
                for i in 0..3 {
                    out[i] += shift[i];
                }
            }
        }
        out
    }

    /// Every setting checked: finite values, a period > 0, an irregularity in `[0, 0.9]`, a
    /// direction that is not zero.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |what: &str, expected: &str, got: String| {
            Err(crate::Error::invalid(
                format!("motion {what}"),
                expected,
                got,
            ))
        };
        if let Some(b) = &self.breathing {
            if !(b.peak_to_peak_mm.is_finite() && b.peak_to_peak_mm >= 0.0) {
                return bad(
                    "breathing peak to peak",
                    "a finite length >= 0, mm",
                    b.peak_to_peak_mm.to_string(),
                );
            }
            if !(b.period_s.is_finite() && b.period_s > 0.05) {
                return bad(
                    "breathing period",
                    "a finite period > 0.05 s",
                    b.period_s.to_string(),
                );
            }
            if !(0.0..=0.9).contains(&b.irregularity) {
                return bad(
                    "breathing irregularity",
                    "a fraction in [0, 0.9]",
                    b.irregularity.to_string(),
                );
            }
            if !b.direction.iter().all(|v| v.is_finite()) || b.direction.iter().all(|v| *v == 0.0) {
                return bad(
                    "breathing direction",
                    "a finite, non-zero vector",
                    format!("{:?}", b.direction),
                );
            }
        }
        if !self.drift_mm_per_s.iter().all(|v| v.is_finite()) {
            return bad("drift", "finite mm/s", format!("{:?}", self.drift_mm_per_s));
        }
        for (t, s) in &self.jumps {
            if !t.is_finite() || !s.iter().all(|v| v.is_finite()) {
                return bad("jump", "a finite time and shift", format!("{t} {s:?}"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_breathing_follows_its_analytic_shape_and_irregular_stays_in_its_band() {
        let regular = BreathingMotion {
            peak_to_peak_mm: 10.0,
            period_s: 4.0,
            irregularity: 0.0,
            direction: [0.0, 0.0, 1.0],
        };
        assert_eq!(regular.displacement_mm(0.0, 1), 0.0);
        assert!((regular.displacement_mm(2.0, 1) - 10.0).abs() < 1e-12);
        // Phase 1/4: 1 - cos^4(pi / 4) = 1 - 1/4.
        assert!((regular.displacement_mm(1.0, 1) - 7.5).abs() < 1e-12);
        assert!((regular.displacement_mm(5.0, 1) - 7.5).abs() < 1e-12);
        let irregular = BreathingMotion {
            irregularity: 0.3,
            ..regular.clone()
        };
        let peak = (0..2000)
            .map(|i| irregular.displacement_mm(f64::from(i) * 0.02, 7))
            .fold(0.0f64, f64::max);
        assert!((7.0..=13.0).contains(&peak), "{peak}");
        // Same seed, same motion; another seed, another.
        assert_eq!(
            irregular.displacement_mm(9.3, 7),
            irregular.displacement_mm(9.3, 7)
        );
        assert_ne!(
            irregular.displacement_mm(9.3, 7),
            irregular.displacement_mm(9.3, 8)
        );
    }

    #[test]
    fn drift_and_jumps_add_from_their_times_on() {
        let motion = SequenceMotion {
            drift_mm_per_s: [1.0, 0.0, 0.0],
            jumps: vec![(2.0, [0.0, 20.0, 0.0])],
            ..SequenceMotion::default()
        };
        assert_eq!(motion.translation_mm(1.0), [1.0, 0.0, 0.0]);
        assert_eq!(motion.translation_mm(3.0), [3.0, 20.0, 0.0]);
        let bad = SequenceMotion {
            drift_mm_per_s: [f64::NAN, 0.0, 0.0],
            ..SequenceMotion::default()
        };
        assert!(bad.validate().is_err());
    }
}
