//! The marcher's copies of its volume in other layouts, each made on first use: the volume
//! with its first two axes swapped (for packets whose slabs cut `i`, a lateral view's), and
//! with two-voxel slabs the pair copies (each slab's two planes averaged into one), with the
//! tracing of two-voxel slabs through them.

use super::{Lane, RayMarcher};
use crate::render::lanes::{sum_packets_on, Fixed, Packet, Voxels, LANES, MAX_GROUP};

/// The largest volume (padded values) whose copy with `i` and `j` swapped the marcher makes
/// for lateral views: 2^28 values, 512 MiB. Larger volumes (and any whose copy cannot be
/// allocated) trace those views in the volume as it is: the same sums, about 1.3-1.4 x
/// slower on the chest CT.
pub(super) const MAX_SWAPPED_VALUES: usize = 1 << 28;

/// Planes of the [`pair_copy`] along an axis of `padded` planes (the volume's `padded - 2`
/// and one on either side): one per slab of two voxels, and one more, a copy of the last, so
/// that every corner a sample based on a last plane may read lies in the copy.
pub(super) fn pair_planes(padded: usize) -> usize {
    (padded - 2).div_ceil(2) + 1
}

/// The padded volume (`dims`) with the planes across `axis` averaged in pairs: plane `c` of
/// the copy is the mean of padded planes `2 c + 1` and `2 c + 2` (voxels `2 c` and `2 c + 1`,
/// both halves of two-voxel slab `c`; past the last voxel the padding repeats it), rounded
/// half to even, so `1 / 131070` of the value range at most from the mean; the copy's last
/// plane repeats the one before. For `axis` 0 the copy has its first two axes swapped, so
/// that the corners a sample reads in pairs lie side by side along its fastest axis. Empty
/// when the copy would exceed [`MAX_SWAPPED_VALUES`] or its memory cannot be had.
pub(super) fn pair_copy(padded: &[u16], dims: [usize; 3], axis: usize) -> Vec<u16> {
    let [px, py, pz] = dims;
    let planes = pair_planes(dims[axis]);
    let len = padded.len() / dims[axis] * planes;
    let mut copy = Vec::new();
    if len > MAX_SWAPPED_VALUES || copy.try_reserve_exact(len).is_err() {
        return copy;
    }
    let mean = |a: u16, b: u16| {
        let sum = u32::from(a) + u32::from(b);
        let half = sum >> 1;
        (half + (sum & half & 1)) as u16
    };
    // The padded planes averaged into copy plane `c` (the last one repeats the one before).
    let pair = |c: usize| {
        let c = c.min(planes - 2);
        (2 * c + 1, (2 * c + 2).min(dims[axis] - 1))
    };
    if axis == 0 {
        // Element (j, c, k) of the copy, `j` fastest; by tiles of 64 rows, as the swapped copy.
        copy.resize(len, 0);
        for k in 0..pz {
            let from = &padded[k * px * py..][..px * py];
            let to = &mut copy[k * planes * py..][..planes * py];
            for j0 in (0..py).step_by(64) {
                let rows = j0..(j0 + 64).min(py);
                for c in 0..planes {
                    let (a, b) = pair(c);
                    for j in rows.clone() {
                        to[c * py + j] = mean(from[a + j * px], from[b + j * px]);
                    }
                }
            }
        }
    } else {
        let out_dims = if axis == 1 {
            [px, planes, pz]
        } else {
            [px, py, planes]
        };
        let row = |j: usize, k: usize| &padded[(j + k * py) * px..][..px];
        for k in 0..out_dims[2] {
            for j in 0..out_dims[1] {
                let ((ja, ka), (jb, kb)) = if axis == 1 {
                    let (a, b) = pair(j);
                    ((a, k), (b, k))
                } else {
                    let (a, b) = pair(k);
                    ((j, a), (j, b))
                };
                copy.extend(
                    row(ja, ka)
                        .iter()
                        .zip(row(jb, kb))
                        .map(|(&a, &b)| mean(a, b)),
                );
            }
        }
    }
    copy
}

impl RayMarcher {
    /// The volume with its first two axes swapped, made on first use (by tiles of 64 rows,
    /// so that both the reads and the writes stay within a few cache lines); `None` when it
    /// is too large ([`MAX_SWAPPED_VALUES`]) or the memory for it could not be had, and then
    /// never tried again.
    pub(super) fn swapped_voxels(&self) -> Option<Voxels<'_>> {
        let [px, py, pz] = self.padded_dims;
        let data = self.swapped.get_or_init(|| {
            let n = self.padded.len();
            let mut swapped = Vec::new();
            if n > MAX_SWAPPED_VALUES || swapped.try_reserve_exact(n).is_err() {
                return swapped;
            }
            swapped.resize(n, 0u16);
            for k in 0..pz {
                let from = &self.padded[k * px * py..][..px * py];
                let to = &mut swapped[k * px * py..][..px * py];
                for j0 in (0..py).step_by(64) {
                    let rows = j0..(j0 + 64).min(py);
                    for i in 0..px {
                        for j in rows.clone() {
                            to[i * py + j] = from[i + j * px];
                        }
                    }
                }
            }
            swapped
        });
        (!data.is_empty()).then_some(Voxels {
            data,
            sy: py,
            sz: px * py,
        })
    }

    /// [`Self::trace_packets`] with two-voxel slabs: every lane's samples lie midway between
    /// the two planes of its slab (trilinear interpolation there is the mean of the planes'
    /// bilinear ones), and each lane is traced in the copy of the volume with those pairs of
    /// planes averaged ([`pair_copy`]), where its samples lie on whole planes: bilinear
    /// interpolation, the corners of one plane read instead of two. Lanes are traced by slab
    /// axis (a packet whose rays cut different axes goes once per axis, each pass with the
    /// other lanes empty), so that a ray's value never depends on the rays beside it.
    pub(super) fn trace_packets_paired(&self, packets: &[&[Lane]], out: &mut [f32]) {
        let entry = self.entry_samples(packets);
        let mut sums = [[0.0f32; LANES]; MAX_GROUP];
        for axis in 0..3 {
            let mine = |lane: &Lane| lane.axis == axis && lane.begin < lane.end;
            if !packets.iter().any(|lanes| lanes.iter().any(mine)) {
                // No copy is made for an axis no ray's slabs cut.
                continue;
            }
            let (voxels, flat_axis) = match self.paired_voxels(axis) {
                Some(voxels) => (voxels, Some(if axis == 2 { 2 } else { 1 })),
                None => (self.voxels(), None),
            };
            let mut set_up = [Packet::default(); MAX_GROUP];
            let mut traced = [0usize; MAX_GROUP];
            let mut count = 0;
            for (c, lanes) in packets.iter().enumerate() {
                if !lanes.iter().any(mine) {
                    continue;
                }
                let packet = &mut set_up[count];
                for (l, lane) in lanes.iter().enumerate().filter(|(_, lane)| mine(lane)) {
                    let start = self.in_pair_copy(axis, lane.start, true);
                    let inc = self.in_pair_copy(axis, lane.inc, false);
                    for a in 0..3 {
                        packet.start[a][l] = start[a];
                        packet.inc[a][l] = inc[a];
                    }
                    packet.begin[l] = lane.begin as f32;
                    packet.end[l] = lane.end as f32;
                }
                packet.flat_axis = flat_axis;
                traced[count] = c;
                count += 1;
            }
            let mut axis_sums = [[0.0f32; LANES]; MAX_GROUP];
            sum_packets_on(
                self.path,
                &voxels,
                &set_up[..count],
                &mut axis_sums[..count],
            );
            for (&c, axis_sums) in traced[..count].iter().zip(&axis_sums) {
                for (l, lane) in packets[c].iter().enumerate() {
                    if lane.axis == axis {
                        sums[c][l] += axis_sums[l];
                    }
                }
            }
        }
        self.finish_packets(packets, &sums, &entry, out);
    }

    /// A position (`point`) or a step between positions of a lane whose two-voxel slabs cut
    /// `axis`, in the padded volume's index space, in the index space of its [`pair_copy`]
    /// (unchanged where there is none): on `axis`, `(x - 1.5) / 2` for a position (the
    /// padded plane `2 c + 1.5`, midway in slab `c`, is the copy's plane `c`), `x / 2` for a
    /// step; the copy of axis 0 has its first two axes swapped. Exact: a slab's mid-plane is
    /// `2 c + 1.5` exactly and a step `2` exactly.
    pub(super) fn in_pair_copy(&self, axis: usize, x: [Fixed; 3], point: bool) -> [Fixed; 3] {
        if self.paired[axis].get().is_none_or(Vec::is_empty) {
            return x;
        }
        let mut x = x;
        let offset = if point { 3 << 31 } else { 0 };
        x[axis] = x[axis].wrapping_sub(offset) >> 1;
        if axis == 0 {
            x.swap(0, 1);
        }
        x
    }

    /// The [`pair_copy`] of the slab axis `axis`, made on first use; `None` when it is too
    /// large ([`MAX_SWAPPED_VALUES`]) or its memory could not be had, and then never tried
    /// again (such rays are traced in the volume as it is: the mean of the two planes
    /// unrounded, at most half a 16-bit step apart per sample).
    pub(super) fn paired_voxels(&self, axis: usize) -> Option<Voxels<'_>> {
        let data =
            self.paired[axis].get_or_init(|| pair_copy(&self.padded, self.padded_dims, axis));
        if data.is_empty() {
            return None;
        }
        let [px, py, _] = self.padded_dims;
        let (sy, sz) = match axis {
            0 => (py, py * pair_planes(px)),
            1 => (px, px * pair_planes(py)),
            _ => (px, px * py),
        };
        Some(Voxels { data, sy, sz })
    }
}
