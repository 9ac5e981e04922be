//! Procedural density after GPU Gems 3 ch. 1 (Geiss), as the thesis uses it: start from −y, add
//! octaves of 3D gradient noise, more octaves on rotated coordinates (no visible lattice, caves and
//! overhangs), carve tunnels, clamp to [0, 1]; iso 0.5, solid at density ≥ iso.
//!
//! Written by hand so that WGSL and OpenCL C can reproduce it (`shaders/*/generate.*`, GPU generation):
//! - Lattice cell and fraction come from **integer** arithmetic on the world coordinate (periods are
//!   powers of two, rotations are integer matrices with orthogonal rows), so a sample depends only on
//!   its world coordinate (never chunk size or order) and stays exact far from the origin.
//! - The hash is integer-only (`hash_u32`, wrapping u32 multiply/xor/shift); no `sin` tricks.
//! - Float operations used: `+ - *`, comparisons, `min`/`max`/`abs`, and the exact conversion of a
//!   small integer to f32. No division, `sqrt` or transcendental functions, so the only cross-backend
//!   difference is FMA contraction (OpenCL kernels disable it with `FP_CONTRACT OFF`).

/// Bumped whenever the generator's output for the same parameters changes (world files record it).
pub const GENERATOR_VERSION: u32 = 1;

/// 32-bit integer hash ("lowbias32", C. Wellons): full avalanche, cheap on every backend.
#[inline]
pub fn hash_u32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// Lattice hash: the coordinates are spread by odd multipliers (Teschner et al.'s primes), mixed,
/// then fully avalanched once. One `hash_u32` per lattice point keeps generation fast; the
/// multipliers make the xor of the three terms collide only on far-apart points.
#[inline]
pub fn hash3(x: i32, y: i32, z: i32, seed: u32) -> u32 {
    let h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    hash_u32(h ^ seed)
}

/// Perlin's improved-noise gradient: dot of one of 12 edge directions with (x, y, z).
#[inline]
pub fn grad3(h: u32, x: f32, y: f32, z: f32) -> f32 {
    let h = h & 15;
    let u = if h < 8 { x } else { y };
    let v = if h < 4 {
        y
    } else if h == 12 || h == 14 {
        x
    } else {
        z
    };
    let a = if h & 1 == 0 { u } else { -u };
    let b = if h & 2 == 0 { v } else { -v };
    a + b
}

#[inline]
pub fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
pub fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a + t * (b - a)
}

/// The corner offsets of a lattice cell in the order the noise blends them.
const CORNERS: [[i32; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// The 8 corner hashes of the lattice cell an octave's last sample fell in. Consecutive samples of
/// a run nearly always share it (the default octaves' cells are 64–512 voxels wide), so
/// [`density_run`] hashes a cell once per run and octave instead of once per sample.
#[derive(Clone, Copy, Debug, Default)]
pub struct CellCache {
    cell: Option<[i32; 3]>,
    h: [u32; 8],
}

/// Gradient noise at `p` with the cell's corner hashes taken from `cache` when `p` lies in its cell
/// (else hashed and kept there): a cached cell gives the same value as a fresh one.
pub fn cached_noise(p: [i32; 3], shift: u32, seed: u32, cache: &mut CellCache) -> f32 {
    let mask = (1i32 << shift) - 1;
    let inv = 1.0 / (1u32 << shift) as f32; // exact: a power of two
    let c = [p[0] >> shift, p[1] >> shift, p[2] >> shift];
    if cache.cell != Some(c) {
        for (h, d) in cache.h.iter_mut().zip(CORNERS) {
            *h = hash3(
                c[0].wrapping_add(d[0]),
                c[1].wrapping_add(d[1]),
                c[2].wrapping_add(d[2]),
                seed,
            );
        }
        cache.cell = Some(c);
    }
    let f = [
        (p[0] & mask) as f32 * inv,
        (p[1] & mask) as f32 * inv,
        (p[2] & mask) as f32 * inv,
    ];
    let u = fade(f[0]);
    let v = fade(f[1]);
    let w = fade(f[2]);
    let g = |k: usize| {
        let d = CORNERS[k];
        grad3(
            cache.h[k],
            f[0] - d[0] as f32,
            f[1] - d[1] as f32,
            f[2] - d[2] as f32,
        )
    };
    let x00 = lerp(g(0), g(1), u);
    let x10 = lerp(g(2), g(3), u);
    let x01 = lerp(g(4), g(5), u);
    let x11 = lerp(g(6), g(7), u);
    lerp(lerp(x00, x10, v), lerp(x01, x11, v), w)
}

/// Gradient noise in about [-1, 1] at integer point `p`, lattice spacing `1 << shift` voxels: the
/// cell's 8 corner hashes, Perlin's gradients, `fade`-weighted trilinear blend ([`cached_noise`]
/// with nothing cached).
pub fn gradient_noise(p: [i32; 3], shift: u32, seed: u32) -> f32 {
    cached_noise(p, shift, seed, &mut CellCache::default())
}

/// Integer rotations (rows orthogonal, equal length): 0 = identity, 1 = |row| 3, 2 = |row| 7.
pub fn rotate(p: [i32; 3], rotation: u32) -> [i32; 3] {
    let m: [[i32; 3]; 3] = match rotation {
        1 => [[2, 1, -2], [-2, 2, -1], [1, 2, 2]],
        2 => [[6, 2, 3], [-3, 6, 2], [-2, -3, 6]],
        _ => [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    };
    let row = |r: [i32; 3]| {
        r[0].wrapping_mul(p[0])
            .wrapping_add(r[1].wrapping_mul(p[1]))
            .wrapping_add(r[2].wrapping_mul(p[2]))
    };
    [row(m[0]), row(m[1]), row(m[2])]
}

use crate::generator::GeneratorParams;

/// The density at integer world sample `p`, in [0, 1]. `seed` selects the terrain: −y scaled,
/// plus the octaves of rotated gradient noise, minus the caves, plus the bedrock, clamped
/// ([`density_run`] of the one sample).
pub fn density(params: &GeneratorParams, seed: u64, p: [i32; 3]) -> f32 {
    let mut out = [0.0f32];
    density_run(params, seed, &[p], &mut out);
    out[0]
}

// `NOISE_BOUND` (a bound on `|gradient_noise|`; `noise_bound_holds` checks it) and
// `SATURATION_MARGIN` (room for f32 rounding: the sums still to come round by at most a few 2⁻²⁴
// of their magnitude each, so [`saturation`] keeps `1/64` plus `2⁻¹⁶` of the magnitudes involved,
// and any amplitude, however large, keeps the answer exact) are shared constants (`layout`).
use crate::layout::{NOISE_BOUND, SATURATION_MARGIN};

/// Whether a sample's density is already decided before its remaining terms: `raw` is the sum so
/// far, `fixed` a term still to come whose value is known (the bedrock), `rest` a bound on the
/// magnitude of all the others (the remaining octaves, [`NOISE_BOUND`] times their amplitudes,
/// and the caves' depth). The final density is `clamp(0.5 + 0.5·raw_final, 0, 1)`, so a raw sum
/// surely ≥ 1 gives exactly 1.0 and one surely ≤ −1 exactly 0.0 whatever the rest adds:
/// returns 2 (1.0), 1 (0.0), or 0 (not decided).
#[inline]
pub fn saturation(raw: f32, fixed: f32, rest: f32) -> u32 {
    let known = raw + fixed;
    let slack = SATURATION_MARGIN + (known.abs() + rest) * (1.0 / 65536.0);
    if known - rest >= 1.0 + slack {
        2
    } else if known + rest <= -1.0 - slack {
        1
    } else {
        0
    }
}

/// The density a [`saturation`] result stands for (0.0 for 1, 1.0 for 2).
#[inline]
pub fn saturated_density(sat: u32) -> f32 {
    if sat == 2 {
        1.0
    } else {
        0.0
    }
}

/// The bedrock term of a sample at height `y` (added after the caves).
#[inline]
pub fn bedrock_term(params: &GeneratorParams, y: f32) -> f32 {
    (params.bedrock_level - y).max(0.0) * params.bedrock_slope
}

/// The bound on the caves' term at height `y`: their depth below the ceiling, none above.
#[inline]
pub fn cave_bound(params: &GeneratorParams, y: f32) -> f32 {
    if y < params.cave_ceiling {
        params.cave_depth.abs()
    } else {
        0.0
    }
}

/// The summed amplitude magnitudes of all octaves (`total`): what the octaves from `i` on can add
/// is at most `NOISE_BOUND · (total − done)`, `done` the magnitudes summed before `i`, as
/// [`density_run`] computes it.
#[inline]
pub fn amplitude_total(params: &GeneratorParams) -> f32 {
    let mut total = 0.0f32;
    for o in params.octaves.iter() {
        total += o.amplitude.abs();
    }
    total
}

/// Octave `i`'s lattice shift (its own, widened with its rotation's scale: a rotated lattice point
/// is 3 or 7 times farther out, so 2 or 3 more bits) and seed, from the terrain's seed word `s0`.
fn octave_lattice(oct: &crate::generator::Octave, i: usize, s0: u32) -> (u32, u32) {
    let extra = match oct.rotation {
        1 => 2,
        2 => 3,
        _ => 0,
    };
    (oct.shift + extra, hash_u32(s0 ^ (i as u32 + 1)))
}

/// The densities of the samples `ps` (a run: a row of a chunk on the CPU, a packed word's 1–4
/// samples in the kernels), octave by octave through one [`CellCache`] each, into `out`: each
/// sample's terms are summed in the same order whatever the run, so `out[j]` is
/// `density(params, seed, ps[j])` bit for bit, at a fraction of the hashing.
///
/// **Saturation**: before each octave and before the caves, a sample whose remaining terms cannot
/// move it off the clamp ([`saturation`]) takes its final value (exactly 0.0 or 1.0, what the full
/// sum clamps to) and skips the rest — air high above the ground, rock deep below it. The bits
/// are those of the full sum (`saturation_changes_nothing`).
pub fn density_run(params: &GeneratorParams, seed: u64, ps: &[[i32; 3]], out: &mut [f32]) {
    let s0 = (seed as u32) ^ hash_u32((seed >> 32) as u32);
    let out = &mut out[..ps.len()];
    // Per sample: 0 while undecided, else its `saturation`.
    let mut sat = vec![0u32; ps.len()];
    for (o, p) in out.iter_mut().zip(ps) {
        *o = (params.ground_level - p[1] as f32) * params.height_slope;
    }
    let total = amplitude_total(params);
    let mut done = 0.0f32;
    for (i, oct) in params.octaves.iter().enumerate() {
        let (shift, octave_seed) = octave_lattice(oct, i, s0);
        let rest_octaves = NOISE_BOUND * (total - done);
        let mut cache = CellCache::default();
        for ((o, p), st) in out.iter_mut().zip(ps).zip(sat.iter_mut()) {
            if *st != 0 {
                continue;
            }
            let y = p[1] as f32;
            *st = saturation(
                *o,
                bedrock_term(params, y),
                rest_octaves + cave_bound(params, y),
            );
            if *st != 0 {
                continue;
            }
            let q = rotate(*p, oct.rotation);
            *o += oct.amplitude * cached_noise(q, shift, octave_seed, &mut cache);
        }
        done += oct.amplitude.abs();
    }
    let cave_seed = hash_u32(s0 ^ 0xCAFE);
    let mut cache = CellCache::default();
    for ((o, p), st) in out.iter_mut().zip(ps).zip(sat.iter()) {
        let y = p[1] as f32;
        let mut st = *st;
        if st == 0 {
            st = saturation(*o, bedrock_term(params, y), cave_bound(params, y));
        }
        if st != 0 {
            *o = saturated_density(st);
            continue;
        }
        let mut raw = *o;
        if y < params.cave_ceiling {
            let c = cached_noise(rotate(*p, 2), params.cave_shift + 3, cave_seed, &mut cache);
            let t = (params.cave_width - c.abs()).max(0.0) * (1.0 / 0.07);
            let fade_in = ((params.cave_ceiling - y) * 0.125).min(1.0);
            raw -= params.cave_depth * t.min(1.0) * fade_in;
        }
        raw += bedrock_term(params, y);
        *o = (0.5 + 0.5 * raw).clamp(0.0, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generator::ParamError;

    #[test]
    fn noise_is_bounded_and_varies() {
        let mut lo = f32::MAX;
        let mut hi = f32::MIN;
        for i in 0..4000 {
            let p = [i * 7 - 9000, (i * 13) % 300 - 150, i * 3];
            let n = gradient_noise(p, 4, 17);
            lo = lo.min(n);
            hi = hi.max(n);
        }
        assert!(lo > -1.5 && hi < 1.5, "{lo} {hi}");
        assert!(hi - lo > 0.8, "noise should vary: {lo} {hi}");
        assert_eq!(
            gradient_noise([0, 0, 0], 4, 17),
            0.0,
            "lattice points are zero"
        );
    }

    #[test]
    fn rotations_have_orthogonal_rows() {
        for r in 1..=2 {
            let e = [
                rotate([1, 0, 0], r),
                rotate([0, 1, 0], r),
                rotate([0, 0, 1], r),
            ];
            // Columns of M are the images of the unit vectors; M orthogonal-scaled ⇒ columns too.
            let dot = |a: [i32; 3], b: [i32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            assert_eq!(dot(e[0], e[1]), 0);
            assert_eq!(dot(e[1], e[2]), 0);
            assert_eq!(dot(e[0], e[0]), dot(e[2], e[2]));
        }
    }

    /// `density_run` over a run (its caches reused) gives the bits of each sample alone (fresh
    /// caches: `density`) for every sample of runs that cross lattice cells,
    /// chunk rows and the cave ceiling, on several seeds and parameter sets (the 12 × 4 runs of a
    /// word reach every lane position; a whole row reuses one cache over 129 samples).
    #[test]
    fn density_run_equals_density() {
        let mut small = GeneratorParams::default();
        for o in small.octaves.iter_mut() {
            o.shift = o.shift.saturating_sub(5).max(1);
        }
        small.cave_shift = 1;
        for (params, seed) in [
            (GeneratorParams::default(), 1u64),
            (GeneratorParams::default(), 0xdead_beef_0123_4567),
            (small, 7),
        ] {
            for start in [[-300, 0, 17], [0, 39, 0], [511, 40, -4], [1000, 90, 1000]] {
                let ps: Vec<[i32; 3]> = (0..129)
                    .map(|x| [start[0] + x, start[1], start[2]])
                    .collect();
                let mut out = vec![0.0f32; ps.len()];
                density_run(&params, seed, &ps, &mut out);
                for (p, v) in ps.iter().zip(&out) {
                    assert_eq!(v.to_bits(), density(&params, seed, *p).to_bits(), "{p:?}");
                }
                // Runs of a packed word: up to 4 samples, here crossing rows (y + 1 after x wraps).
                for w in 0..12 {
                    let run: Vec<[i32; 3]> = (0..4)
                        .map(|j| {
                            let i = w * 4 + j + 120;
                            [start[0] + i % 129, start[1] + i / 129, start[2]]
                        })
                        .collect();
                    let mut out = [0.0f32; 4];
                    density_run(&params, seed, &run, &mut out);
                    for (p, v) in run.iter().zip(&out) {
                        assert_eq!(v.to_bits(), density(&params, seed, *p).to_bits(), "{p:?}");
                    }
                }
            }
        }
    }

    /// `NOISE_BOUND` bounds the noise: the blend's bound function on a 65³ grid of the cell
    /// stays below 1.0364 + its spacing's worth, and the noise itself below 1.0364 + 1e-4 over
    /// lattice fractions of every shift the default octaves use.
    #[test]
    fn noise_bound_holds() {
        let n = 64;
        let mut sup = 0.0f64;
        let fadef = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
        for i in 0..=n {
            for j in 0..=n {
                for k in 0..=n {
                    let f = [i, j, k].map(|c| c as f64 / n as f64);
                    let w = f.map(fadef);
                    let mut b = 0.0;
                    for d in CORNERS {
                        let mut wt = 1.0;
                        let mut v = [0.0f64; 3];
                        for a in 0..3 {
                            wt *= if d[a] == 1 { w[a] } else { 1.0 - w[a] };
                            v[a] = (f[a] - d[a] as f64).abs();
                        }
                        v.sort_by(|x, y| y.total_cmp(x));
                        b += wt * (v[0] + v[1]);
                    }
                    sup = sup.max(b);
                }
            }
        }
        assert!(sup > 1.03 && sup < 1.037, "{sup}");
        assert!(sup + 0.02 < NOISE_BOUND as f64);
        let mut hi = 0.0f32;
        for i in 0..200_000i32 {
            let p = [i.wrapping_mul(7919) % 4096, (i * 31) % 512 - 256, i / 3];
            let shift = 3 + (i as u32 % 8);
            hi = hi.max(gradient_noise(p, shift, i as u32).abs());
        }
        assert!(hi < 1.0365, "{hi}");
    }

    /// The generator without the saturation test (`density_run` before it), term for term.
    fn density_full(params: &GeneratorParams, seed: u64, p: [i32; 3]) -> f32 {
        let s0 = (seed as u32) ^ hash_u32((seed >> 32) as u32);
        let mut raw = (params.ground_level - p[1] as f32) * params.height_slope;
        for (i, oct) in params.octaves.iter().enumerate() {
            let (shift, octave_seed) = octave_lattice(oct, i, s0);
            raw += oct.amplitude * gradient_noise(rotate(p, oct.rotation), shift, octave_seed);
        }
        let y = p[1] as f32;
        if y < params.cave_ceiling {
            let c = gradient_noise(rotate(p, 2), params.cave_shift + 3, hash_u32(s0 ^ 0xCAFE));
            let t = (params.cave_width - c.abs()).max(0.0) * (1.0 / 0.07);
            let fade_in = ((params.cave_ceiling - y) * 0.125).min(1.0);
            raw -= params.cave_depth * t.min(1.0) * fade_in;
        }
        raw += (params.bedrock_level - y).max(0.0) * params.bedrock_slope;
        (0.5 + 0.5 * raw).clamp(0.0, 1.0)
    }

    /// The saturation test changes no bit: rows of samples from far below to far above the
    /// ground, on the default parameters, steep ones (most samples decided before their first
    /// octave), huge amplitudes and negative cave depths, equal the full sum bit for bit; and the
    /// test does decide many of them early (else this would check nothing).
    #[test]
    fn saturation_changes_nothing() {
        let steep = GeneratorParams {
            height_slope: 1.0 / 8.0,
            ..Default::default()
        };
        let mut huge = GeneratorParams::default();
        huge.octaves[0].amplitude = 3.0e5;
        huge.height_slope = 2.0e4;
        let mut negative = GeneratorParams {
            cave_depth: -1.4,
            ..Default::default()
        };
        negative.octaves[1].amplitude = -0.55;
        let mut decided = 0usize;
        let mut total = 0usize;
        for (params, seed) in [
            (GeneratorParams::default(), 1u64),
            (GeneratorParams::default(), 0x0123_4567_89ab_cdef),
            (steep, 3),
            (huge, 5),
            (negative, 9),
        ] {
            let amp = NOISE_BOUND * amplitude_total(&params);
            for y in (-64..200).step_by(3) {
                let ps: Vec<[i32; 3]> = (0..129).map(|x| [x * 5 - 300, y, 77 - x]).collect();
                let mut out = vec![0.0f32; ps.len()];
                density_run(&params, seed, &ps, &mut out);
                for (p, v) in ps.iter().zip(&out) {
                    let full = density_full(&params, seed, *p);
                    assert_eq!(v.to_bits(), full.to_bits(), "{p:?}: {v} vs {full}");
                    let yf = p[1] as f32;
                    let raw0 = (params.ground_level - yf) * params.height_slope;
                    let rest = amp + cave_bound(&params, yf);
                    if saturation(raw0, bedrock_term(&params, yf), rest) != 0 {
                        decided += 1;
                    }
                    total += 1;
                }
            }
        }
        assert!(
            decided * 5 > total,
            "{decided} of {total} decided before any octave"
        );
    }

    #[test]
    fn density_is_ground_like() {
        let p = GeneratorParams::default();
        // Far below ground: solid; far above: air (on average over many columns).
        let mut below = 0;
        let mut above = 0;
        for i in 0..200 {
            if density(&p, 1, [i * 37, 2, i * 11]) >= 0.5 {
                below += 1;
            }
            if density(&p, 1, [i * 37, 127, i * 11]) < 0.5 {
                above += 1;
            }
        }
        // Caves may reach down to the floor in a rare column (measured: 1 of 200 at y = 2).
        assert!(below > 190, "{below}");
        assert!(above > 190, "{above}");
    }

    #[test]
    fn validation_rejects_absurd_params() {
        let mut p = GeneratorParams::default();
        p.octaves[0].shift = 40;
        assert!(matches!(
            p.validate(),
            Err(ParamError::OctaveShift { index: 0, .. })
        ));
        let p = GeneratorParams {
            height_slope: f32::NAN,
            ..Default::default()
        };
        assert_eq!(p.validate(), Err(ParamError::NotFinite("height_slope")));
        assert!(GeneratorParams::for_height(32).validate().is_ok());
    }
}
