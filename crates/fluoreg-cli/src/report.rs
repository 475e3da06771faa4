//! Turning library values into JSON for result files.

use nalgebra::{Matrix3x4, Matrix4};
use serde_json::{json, Value};

/// A 4x4 matrix as row-major nested arrays.
pub fn matrix4(m: &Matrix4<f64>) -> Value {
    json!((0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

/// A 3x4 matrix as row-major nested arrays.
pub fn matrix3x4(m: &Matrix3x4<f64>) -> Value {
    json!((0..3)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_are_row_major() {
        let m = Matrix4::from_fn(|r, c| (r * 10 + c) as f64);
        assert_eq!(matrix4(&m)[1][3], json!(13.0));
        let p = Matrix3x4::from_fn(|r, c| (r * 10 + c) as f64);
        assert_eq!(matrix3x4(&p)[2][0], json!(20.0));
    }
}
