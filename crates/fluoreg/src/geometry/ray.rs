//! Ray / axis-aligned box clipping (the slab method of Kay and Kajiya, 1986).

use nalgebra::Vector3;

/// The parameter interval `[t_enter, t_exit]` where `origin + t * direction` lies inside the
/// box `[lo, hi]`, intersected with `[t_min, t_max]`; `None` when the ray misses the box or the
/// interval is empty. A zero direction component is handled (the ray is parallel to that slab).
pub fn clip_to_box(
    origin: &Vector3<f64>,
    direction: &Vector3<f64>,
    lo: &Vector3<f64>,
    hi: &Vector3<f64>,
    t_min: f64,
    t_max: f64,
) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (t_min, t_max);
    for axis in 0..3 {
        let (o, d) = (origin[axis], direction[axis]);
        if d == 0.0 {
            if o < lo[axis] || o > hi[axis] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d;
        let (mut a, mut b) = ((lo[axis] - o) * inv, (hi[axis] - o) * inv);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        t0 = t0.max(a);
        t1 = t1.min(b);
        if t0 >= t1 {
            return None;
        }
    }
    Some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clips_axis_and_oblique_rays_and_misses() {
        let lo = Vector3::new(-1.0, -1.0, -1.0);
        let hi = Vector3::new(1.0, 1.0, 1.0);
        let o = Vector3::new(-5.0, 0.0, 0.0);
        let (a, b) = clip_to_box(&o, &Vector3::new(10.0, 0.0, 0.0), &lo, &hi, 0.0, 1.0).unwrap();
        assert!((a - 0.4).abs() < 1e-12 && (b - 0.6).abs() < 1e-12);
        // Oblique: enters the x = -1 face at t = 0.4 (y = 0.8), leaves through y = 1 at t = 0.5
        // before it reaches x = 1.
        let d = Vector3::new(10.0, 2.0, 0.0);
        let (a, b) = clip_to_box(&o, &d, &lo, &hi, 0.0, 1.0).unwrap();
        assert!((a - 0.4).abs() < 1e-12, "{a}");
        assert!((b - 0.5).abs() < 1e-12, "{b}");
        // Parallel and outside: miss.
        let o2 = Vector3::new(-5.0, 3.0, 0.0);
        assert!(clip_to_box(&o2, &Vector3::new(10.0, 0.0, 0.0), &lo, &hi, 0.0, 1.0).is_none());
        // Stops before the box: miss.
        assert!(clip_to_box(&o, &Vector3::new(3.0, 0.0, 0.0), &lo, &hi, 0.0, 1.0).is_none());
        // Starts inside.
        let (a, _) = clip_to_box(&Vector3::zeros(), &Vector3::x(), &lo, &hi, 0.0, 5.0).unwrap();
        assert_eq!(a, 0.0);
    }
}
