//! The empty-space map both renderers jump far-empty ray ends with: per block of `BLOCK^3`
//! voxels, the Chebyshev distance (in blocks) to the nearest block that is not empty. What
//! counts as empty is each renderer's (the marcher's trilinear reach goes a voxel beyond a
//! block, Siddon's does not), so each builds the empty flags and this module the distances.

/// log2 of the block side of the empty-space map (8 voxels).
pub(crate) const BLOCK_SHIFT: u32 = 3;
pub(crate) const BLOCK: usize = 1 << BLOCK_SHIFT;

/// How far (voxels, on every axis) a point may move from anywhere in a block at Chebyshev
/// distance `distance` (blocks) from the nearest non-empty block and still be in an empty
/// block: `distance - 1` blocks, less a margin for the rounding of positions.
pub(crate) fn empty_reach(distance: u8) -> f64 {
    (distance as f64 - 1.0) * BLOCK as f64 - 0.01
}

/// The cap of the empty-space distance map (in blocks).
pub(crate) const MAX_BLOCK_DISTANCE: u8 = 16;

/// Per block, the Chebyshev distance in blocks to the nearest non-empty block, capped at
/// [`MAX_BLOCK_DISTANCE`] (0 for a non-empty block): one pass per axis, each the minimum over
/// the row of `max(|offset|, distance so far)`, which composes to the 3D Chebyshev distance.
pub(crate) fn block_distances(empty: &[bool], dims: [usize; 3]) -> Vec<u8> {
    let cap = MAX_BLOCK_DISTANCE;
    let mut d: Vec<u8> = empty.iter().map(|&e| if e { cap } else { 0 }).collect();
    let stride = [1, dims[0], dims[0] * dims[1]];
    for axis in 0..3 {
        let previous = d.clone();
        let n = dims[axis] as isize;
        for (b, out) in d.iter_mut().enumerate() {
            let c = ((b / stride[axis]) % dims[axis]) as isize;
            let lo = (c - cap as isize).max(0);
            let hi = (c + cap as isize).min(n - 1);
            for o in lo..=hi {
                let at = (b as isize + (o - c) * stride[axis] as isize) as usize;
                let via = (o - c).unsigned_abs().min(cap as usize) as u8;
                *out = (*out).min(via.max(previous[at]));
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_distances_are_chebyshev_distances_to_the_nearest_full_block() {
        let dims = [9, 7, 5];
        let full = [[1, 2, 0], [7, 6, 4], [4, 0, 2]];
        let empty: Vec<bool> = (0..dims.iter().product::<usize>())
            .map(|b| {
                let c = [b % 9, (b / 9) % 7, b / 63];
                !full.contains(&c)
            })
            .collect();
        let d = block_distances(&empty, dims);
        for (b, &got) in d.iter().enumerate() {
            let c = [b % 9, (b / 9) % 7, b / 63];
            let expected = full
                .iter()
                .map(|f| (0..3).map(|a| c[a].abs_diff(f[a])).max().unwrap())
                .min()
                .unwrap();
            assert_eq!(
                got as usize,
                expected.min(MAX_BLOCK_DISTANCE as usize),
                "{c:?}"
            );
        }
    }
}
