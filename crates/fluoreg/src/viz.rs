//! Pictures for people: windowing to 8 bits and edge overlays. No file I/O here.

use crate::volume::Image2;

/// The values at two quantiles of an image (e.g. 0.01 and 0.99), for a robust display window.
pub fn quantile_window(image: &Image2<f32>, lo: f64, hi: f64) -> (f32, f32) {
    let mut v: Vec<f32> = image
        .data
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f32::total_cmp);
    (sorted_quantile(&v, lo), sorted_quantile(&v, hi))
}

/// The value at quantile `q` (clamped to 0..1) of ascending `sorted` values, nearest rank; 0
/// for no values.
pub fn sorted_quantile(sorted: &[f32], q: f64) -> f32 {
    match sorted.len() {
        0 => 0.0,
        n => sorted[((n - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize],
    }
}

/// Map `[lo, hi]` linearly to `[0, 255]`, clamping (a constant window maps to 0).
pub fn window_to_u8(image: &Image2<f32>, lo: f32, hi: f32) -> Image2<u8> {
    let scale = if hi > lo { 255.0 / (hi - lo) } else { 0.0 };
    Image2 {
        width: image.width,
        height: image.height,
        data: image
            .data
            .iter()
            .map(|&x| ((x - lo) * scale).clamp(0.0, 255.0).round() as u8)
            .collect(),
    }
}

/// Sobel gradient magnitude (edges clamped).
pub fn gradient_magnitude(image: &Image2<f32>) -> Image2<f32> {
    let (gx, gy) = crate::metric::sobel(&image.data, image.width, image.height);
    Image2 {
        width: image.width,
        height: image.height,
        data: gx
            .iter()
            .zip(&gy)
            .map(|(a, b)| (a * a + b * b).sqrt())
            .collect(),
    }
}

/// The target in grey with the DRR's strongest edges (its top 8 % of Sobel gradient
/// magnitudes) painted in `colour`: where the two line up, the registration is right.
pub fn edge_overlay(target: &Image2<f32>, drr: &Image2<f32>, colour: [u8; 3]) -> Image2<[u8; 3]> {
    let (lo, hi) = quantile_window(target, 0.01, 0.99);
    let grey = window_to_u8(target, lo, hi);
    let edges = gradient_magnitude(drr);
    let (_, threshold) = quantile_window(&edges, 0.0, 0.92);
    let data = grey
        .data
        .iter()
        .zip(&edges.data)
        .map(|(&g, &e)| {
            if e >= threshold && e > 0.0 {
                colour
            } else {
                [g, g, g]
            }
        })
        .collect();
    Image2 {
        width: target.width,
        height: target.height,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windowing_and_edges() {
        let img = Image2::new(4, 1, vec![0.0, 1.0, 2.0, 3.0]).unwrap();
        assert_eq!(window_to_u8(&img, 1.0, 2.0).data, vec![0, 0, 255, 255]);
        assert_eq!(window_to_u8(&img, 1.0, 1.0).data, vec![0; 4]);
        // A vertical step edge: gradient only next to the step.
        let step = Image2::new(
            6,
            3,
            (0..18).map(|i| if i % 6 < 3 { 0.0 } else { 1.0 }).collect(),
        )
        .unwrap();
        let g = gradient_magnitude(&step);
        assert_eq!(g.get(0, 1), 0.0);
        assert!(g.get(2, 1) > 0.0 && g.get(3, 1) > 0.0);
        let o = edge_overlay(&step, &step, [0, 255, 0]);
        assert_eq!(o.get(2, 1), [0, 255, 0]);
        assert_eq!(o.get(0, 1), [0, 0, 0]);
    }
}
