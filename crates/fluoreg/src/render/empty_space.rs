//! The empty-space map both renderers jump far-empty ray ends with: per block of `BLOCK^3`
//! voxels, the Chebyshev distance (in blocks) to the nearest block that is not empty. What
//! counts as empty is each renderer's (the marcher's trilinear reach goes a voxel beyond a
//! block, Siddon's does not): [`occupied_blocks`] takes the reach, [`block_distances`] the
//! flags.

/// log2 of the block side of the empty-space map (8 voxels).
pub(crate) const BLOCK_SHIFT: u32 = 3;
pub(crate) const BLOCK: usize = 1 << BLOCK_SHIFT;

/// How far (voxels, on every axis) a point may move from anywhere in a block at Chebyshev
/// distance `distance` (blocks) from the nearest non-empty block and still be in an empty
/// block: `distance - 1` blocks, less a margin for the rounding of positions.
pub(crate) fn empty_reach(distance: u8) -> f64 {
    (distance as f64 - 1.0) * BLOCK as f64 - 0.01
}

/// Per block of `BLOCK^3` voxels of a volume of `dims` (`data`, `i` fastest; blocks `i`
/// fastest, `dims / BLOCK` rounded up a side), whether a voxel other than `zero` lies in the
/// block grown by `reach` voxels (0 or 1) on its high sides: the blocks a sample based in
/// them may read a non-zero voxel from (the marcher's trilinear corners reach 1 voxel on,
/// Siddon's voxels 0). Row by row, a block's part of a row at a time: no voxel's index is
/// divided out of its linear position (three integer divisions per non-zero voxel made this
/// most of building either renderer for a CT).
pub(crate) fn occupied_blocks<T: Copy + PartialEq>(
    data: &[T],
    dims: [usize; 3],
    zero: T,
    reach: usize,
) -> Vec<bool> {
    let block_dims = dims.map(|d| d.div_ceil(BLOCK));
    let [bx, by, _] = block_dims;
    let [nx, ny, _] = dims;
    let mut occupied = vec![false; block_dims.iter().product()];
    // The blocks along an axis whose grown extent holds coordinate `c`: its own, and, with a
    // reach, the one below when `c` is on a block's low face.
    let owners = |c: usize| {
        let own = c >> BLOCK_SHIFT;
        let below = (reach > 0 && c > 0 && c & (BLOCK - 1) == 0).then(|| own - 1);
        std::iter::once(own).chain(below)
    };
    let mut in_row = vec![false; bx];
    for (r, row) in data.chunks_exact(nx.max(1)).enumerate() {
        for (b, flag) in in_row.iter_mut().enumerate() {
            let part = &row[b * BLOCK..(b * BLOCK + BLOCK + reach).min(nx)];
            *flag = part.iter().any(|&v| v != zero);
        }
        if !in_row.contains(&true) {
            continue;
        }
        for bk in owners(r / ny) {
            for bj in owners(r % ny) {
                let first = bx * (bj + by * bk);
                for (o, &flag) in occupied[first..first + bx].iter_mut().zip(&in_row) {
                    *o |= flag;
                }
            }
        }
    }
    occupied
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
    use rand::{Rng, SeedableRng};

    /// The blocks row by row are the definition voxel by voxel (each non-zero voxel marks its
    /// own block and, with a reach, the blocks below it whose grown extent holds it), with
    /// reaches 0 and 1, on random volumes of odd shapes (partial blocks on every axis, rows
    /// shorter than a block) from empty to dense.
    #[test]
    fn occupied_blocks_match_the_voxel_by_voxel_definition() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for case in 0..80 {
            let dims = [2, 2, 2].map(|_| rng.gen_range(1..30));
            let density = [0.0, 0.001, 0.01, 0.2][case % 4];
            let reach = case / 4 % 2;
            let data: Vec<u16> = (0..dims.iter().product::<usize>())
                .map(|_| if rng.gen_bool(density) { 7 } else { 3 })
                .collect();
            let block_dims = dims.map(|d| d.div_ceil(BLOCK));
            let mut expected = vec![false; block_dims.iter().product()];
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        if data[i + dims[0] * (j + dims[1] * k)] == 3 {
                            continue;
                        }
                        let owners = |c: usize| {
                            let mut o = vec![c / BLOCK];
                            if reach == 1 && c > 0 && c.is_multiple_of(BLOCK) {
                                o.push(c / BLOCK - 1);
                            }
                            o
                        };
                        for &bk in &owners(k) {
                            for &bj in &owners(j) {
                                for &bi in &owners(i) {
                                    let b = bi + block_dims[0] * (bj + block_dims[1] * bk);
                                    expected[b] = true;
                                }
                            }
                        }
                    }
                }
            }
            let got = occupied_blocks(&data, dims, 3, reach);
            assert_eq!(got, expected, "case {case}, dims {dims:?}, reach {reach}");
        }
    }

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
