//! Tests of the marcher's packet loops: every path against the scalar loop and trilinear
//! interpolation written out, groups against single packets, positions outside the volume.

use super::*;

/// A packet of random rays through a random 16-bit volume, some ending outside it.
fn random_case(seed: u64) -> (Vec<u16>, [usize; 3], Packet) {
    let mut state = seed;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 33) as u32
    };
    let dims = [19, 13, 11];
    let data: Vec<u16> = (0..dims.iter().product::<usize>())
        .map(|_| next() as u16)
        .collect();
    let mut p = Packet::default();
    let unit = |n: u32| n as f32 / u32::MAX as f32 * 2.0;
    for l in 0..LANES {
        for a in 0..3 {
            p.start[a][l] = to_fixed((1.0 + unit(next()) * (dims[a] as f32 - 3.0) * 0.5) as f64);
            p.inc[a][l] = to_fixed(((unit(next()) - 0.5) * 0.3) as f64);
        }
        p.begin[l] = (next() % 5) as f32;
        p.end[l] = p.begin[l] + (next() % 60) as f32;
    }
    (data, dims, p)
}

/// Makes `axis` (if any) the packet's flat axis: whole positions on it, stepping by whole
/// voxels (the marcher's slabs of one voxel).
fn make_flat(packet: &mut Packet, axis: Option<usize>) {
    let Some(axis) = axis else { return };
    for l in 0..LANES {
        packet.start[axis][l] = to_fixed(from_fixed(packet.start[axis][l]).floor());
        packet.inc[axis][l] = to_fixed(if l % 2 == 0 { 1.0 } else { -1.0 });
        // Stay within the axis's voxels, through the clamp when not.
        packet.end[l] = packet.end[l].min(packet.begin[l] + 8.0);
    }
    packet.flat_axis = Some(axis);
}

/// Packets traced together (taking turns in one loop) get, on every path, each the sums
/// it gets alone, to the bit, and the scalar loop's to float rounding, whatever the
/// group's size and however their lengths differ (some lanes take many turns).
#[test]
fn packets_traced_together_get_their_own_sums() {
    let (data, dims, _) = random_case(100);
    let voxels = Voxels {
        data: &data,
        sy: dims[0],
        sz: dims[0] * dims[1],
    };
    for (case, axis) in [None, Some(1), Some(2)].into_iter().enumerate() {
        let packets: Vec<Packet> = (0..MAX_GROUP as u64)
            .map(|c| {
                let mut packet = random_case(200 + 10 * case as u64 + c).2;
                make_flat(&mut packet, axis);
                packet
            })
            .collect();
        for path in InnerLoop::available(&voxels) {
            let alone: Vec<[f32; LANES]> = packets
                .iter()
                .map(|p| sum_packet_on(path, &voxels, p))
                .collect();
            for n in 1..=MAX_GROUP {
                let mut together = vec![[0.0f32; LANES]; n];
                sum_packets_on(path, &voxels, &packets[..n], &mut together);
                for (c, (a, b)) in alone.iter().zip(&together).enumerate() {
                    let plain = sum_packet_scalar(&voxels, &packets[c]);
                    for l in 0..LANES {
                        let tolerance = 1e-5 * plain[l].abs().max(1.0);
                        assert!(
                            (b[l] - plain[l]).abs() <= tolerance,
                            "{} axis {axis:?}: packet {c} of {n}, lane {l}: {} vs {}",
                            path.name(),
                            b[l],
                            plain[l]
                        );
                    }
                    assert_eq!(
                        a.map(f32::to_bits),
                        b.map(f32::to_bits),
                        "{} axis {axis:?}: packet {c} of {n}",
                        path.name()
                    );
                }
            }
        }
    }
}

/// Every path this CPU runs (on an AVX-512 machine: AVX-512, AVX2 and scalar) gives the
/// scalar path's sums to float rounding, with and without a flat axis (positions whole
/// on `j` or `k`, stepping by whole voxels: the marcher's slabs of one voxel).
#[test]
fn simd_and_scalar_packets_agree() {
    for seed in 0..150 {
        let (data, dims, mut packet) = random_case(seed);
        make_flat(&mut packet, [None, Some(1), Some(2)][seed as usize % 3]);
        let voxels = Voxels {
            data: &data,
            sy: dims[0],
            sz: dims[0] * dims[1],
        };
        let plain = sum_packet_scalar(&voxels, &packet);
        for path in InnerLoop::available(&voxels) {
            let fast = sum_packet_on(path, &voxels, &packet);
            for l in 0..LANES {
                let tolerance = 1e-5 * plain[l].abs().max(1.0);
                assert!(
                    (fast[l] - plain[l]).abs() <= tolerance,
                    "{} seed {seed} lane {l}: {} vs {}",
                    path.name(),
                    fast[l],
                    plain[l]
                );
            }
        }
    }
}

/// The scalar path against trilinear interpolation written out from its definition, in
/// f64, inside the volume.
#[test]
fn scalar_packet_is_trilinear_interpolation() {
    let (data, dims, mut packet) = random_case(7);
    let value = |i: usize, j: usize, k: usize| data[i + dims[0] * (j + dims[1] * k)] as f64;
    for l in 0..LANES {
        // Keep every sample inside: start in the middle, short rays.
        packet.end[l] = packet.begin[l] + 3.0;
    }
    let voxels = Voxels {
        data: &data,
        sy: dims[0],
        sz: dims[0] * dims[1],
    };
    let sums = sum_packet_scalar(&voxels, &packet);
    for l in 0..LANES {
        let mut expected = 0.0;
        let mut s = packet.begin[l];
        while s < packet.end[l] {
            let p: [f64; 3] = std::array::from_fn(|a| {
                from_fixed(fixed_at(packet.start[a][l], packet.inc[a][l], s as i64))
            });
            let c = p.map(|x| x.floor() as usize);
            let w = [0, 1, 2].map(|a| p[a] - c[a] as f64);
            for (di, dj, dk) in (0..8).map(|n| (n & 1, (n >> 1) & 1, n >> 2)) {
                let weight = |d: usize, w: f64| if d == 1 { w } else { 1.0 - w };
                expected += weight(di, w[0])
                    * weight(dj, w[1])
                    * weight(dk, w[2])
                    * value(c[0] + di, c[1] + dj, c[2] + dk);
            }
            s += 1.0;
        }
        assert!(
            (sums[l] as f64 - expected).abs() <= 1e-5 * expected.max(1.0),
            "lane {l}: {} vs {expected}",
            sums[l]
        );
    }
}

#[test]
fn positions_outside_the_volume_read_inside_it() {
    let data = vec![7u16; 4 * 4 * 4];
    let voxels = Voxels {
        data: &data,
        sy: 4,
        sz: 16,
    };
    let mut packet = Packet::default();
    // Far outside, saturated (1e12 voxels), NaN (0), and steps that wrap around.
    let far = [1e9, -1e9, 1e12, f64::NAN].map(to_fixed);
    for l in 0..LANES {
        for a in 0..3 {
            packet.start[a][l] = far[(l + a) % 4];
            packet.inc[a][l] = [0, i64::MAX / 3, i64::MIN / 5][(l + 2 * a) % 3];
        }
        packet.end[l] = 2.0;
    }
    // Every clamped read is a 7: two samples of 7 per lane on every path (and no read
    // outside the slice).
    let paths = InnerLoop::available(&voxels);
    for sums in paths.iter().map(|&p| sum_packet_on(p, &voxels, &packet)) {
        for (l, sum) in sums.iter().enumerate() {
            assert_eq!(*sum, 14.0, "lane {l}");
        }
    }
}

/// The two AVX2 paths, gathers and scalar loads, give the same sums to the bit (they read
/// the same values and do the same arithmetic), on random packets with and without a flat
/// axis, some lanes ending outside the volume.
#[test]
#[cfg_attr(not(fluoreg_host_avx2), ignore = "this CPU has no AVX2")]
fn avx2_loads_and_gathers_give_the_same_sums() {
    let (data, dims, _) = random_case(0);
    let voxels = Voxels {
        data: &data,
        sy: dims[0],
        sz: dims[0] * dims[1],
    };
    let paths = InnerLoop::available(&voxels);
    let avx2: Vec<InnerLoop> = paths
        .into_iter()
        .filter(|p| p.name().starts_with("avx2"))
        .collect();
    assert_eq!(avx2.len(), 2, "both AVX2 paths run on an AVX2 CPU");
    for seed in 0..60 {
        let (data, dims, mut packet) = random_case(300 + seed);
        make_flat(&mut packet, [None, Some(1), Some(2)][seed as usize % 3]);
        let voxels = Voxels {
            data: &data,
            sy: dims[0],
            sz: dims[0] * dims[1],
        };
        let [a, b] = [avx2[0], avx2[1]].map(|p| sum_packet_on(p, &voxels, &packet));
        assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "seed {seed}");
    }
}
