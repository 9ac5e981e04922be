//! Comparing two renders of the same frame (backend against reference, backend against backend):
//! statistics, named tolerances, and diff images on a mismatch.
//!
//! Integer outputs must match exactly except where a float difference of a few ULP legitimately
//! moves a ray across a cell face; floats get tolerances that the callers name and justify.

use std::path::{Path, PathBuf};

use crate::layout::{PixelOut, MISS_DISTANCE, NO_HIT};

/// Differences between two renders.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CompareStats {
    pub pixels: usize,
    /// Pixels where one hit and the other missed.
    pub hit_mismatch: usize,
    /// Pixels where both hit but chunk or voxel differ.
    pub voxel_mismatch: usize,
    /// Of the hits in both: max and mean |Δdist| relative to the distance.
    pub max_rel_dist: f64,
    pub mean_rel_dist: f64,
    /// Per-channel colour difference (0–255): max and mean over all pixels and channels.
    pub max_color: u32,
    pub mean_color: f64,
    /// Pixels with any channel differing by more than 8 levels.
    pub color_outliers: usize,
    /// Pixels whose outputs were never written (poison still present) or are not finite.
    pub unwritten: usize,
}

/// Poison value for output buffers: every field set to `0xFFFF_FFFF` (dist is then a NaN).
pub const POISON: PixelOut = PixelOut {
    color: 0xFFFF_FFFF,
    dist: f32::from_bits(0xFFFF_FFFF),
    chunk: 0xFFFF_FFFF,
    voxel: 0xFFFF_FFFF,
    steps: 0xFFFF_FFFF,
    shadow_steps: 0xFFFF_FFFF,
    reflect_steps: 0xFFFF_FFFF,
    secondary_rays: 0xFFFF_FFFF,
};

fn unwritten(p: &PixelOut) -> bool {
    !p.dist.is_finite()
        || p.steps == 0xFFFF_FFFF
        || (p.dist == MISS_DISTANCE) != (p.chunk == NO_HIT)
}

pub fn compare(reference: &[PixelOut], actual: &[PixelOut]) -> CompareStats {
    assert_eq!(reference.len(), actual.len(), "renders of different sizes");
    let mut s = CompareStats {
        pixels: reference.len(),
        ..Default::default()
    };
    let mut rel_sum = 0.0;
    let mut rel_n = 0usize;
    let mut col_sum = 0u64;
    for (r, a) in reference.iter().zip(actual) {
        if unwritten(a) || unwritten(r) {
            s.unwritten += 1;
            continue;
        }
        let rh = r.chunk != NO_HIT;
        let ah = a.chunk != NO_HIT;
        if rh != ah {
            s.hit_mismatch += 1;
        } else if rh {
            if r.chunk != a.chunk || r.voxel != a.voxel {
                s.voxel_mismatch += 1;
            }
            let rel = ((r.dist - a.dist).abs() / r.dist.abs().max(1.0)) as f64;
            s.max_rel_dist = s.max_rel_dist.max(rel);
            rel_sum += rel;
            rel_n += 1;
        }
        let mut worst = 0;
        for ch in 0..4 {
            let x = (r.color >> (8 * ch)) & 0xFF;
            let y = (a.color >> (8 * ch)) & 0xFF;
            let d = x.abs_diff(y);
            worst = worst.max(d);
            col_sum += d as u64;
        }
        s.max_color = s.max_color.max(worst);
        if worst > 8 {
            s.color_outliers += 1;
        }
    }
    s.mean_rel_dist = if rel_n > 0 {
        rel_sum / rel_n as f64
    } else {
        0.0
    };
    s.mean_color = col_sum as f64 / (4 * s.pixels.max(1)) as f64;
    s
}

/// Named tolerances for a comparison; every field is justified where it is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Fraction of pixels allowed to differ in hit/miss or hit voxel.
    pub id_fraction: f64,
    pub max_rel_dist: f64,
    pub mean_color: f64,
    /// Fraction of pixels allowed a colour difference of more than 8 levels.
    pub color_outlier_fraction: f64,
}

impl CompareStats {
    /// `Ok` if within `tol`, else a description of every violated bound.
    pub fn check(&self, tol: &Tolerance) -> Result<(), String> {
        let n = self.pixels.max(1) as f64;
        let mut errs = Vec::new();
        if self.unwritten > 0 {
            errs.push(format!("{} pixels unwritten or not finite", self.unwritten));
        }
        let ids = (self.hit_mismatch + self.voxel_mismatch) as f64 / n;
        if ids > tol.id_fraction {
            errs.push(format!(
                "hit/voxel mismatches {:.4}% > {:.4}% (hit {}, voxel {})",
                ids * 100.0,
                tol.id_fraction * 100.0,
                self.hit_mismatch,
                self.voxel_mismatch
            ));
        }
        if self.max_rel_dist > tol.max_rel_dist {
            errs.push(format!(
                "max relative distance error {:.3e} > {:.3e}",
                self.max_rel_dist, tol.max_rel_dist
            ));
        }
        if self.mean_color > tol.mean_color {
            errs.push(format!(
                "mean colour difference {:.3} > {:.3}",
                self.mean_color, tol.mean_color
            ));
        }
        if self.color_outliers as f64 / n > tol.color_outlier_fraction {
            errs.push(format!(
                "{} pixels differ by more than 8 levels ({:.4}% > {:.4}%)",
                self.color_outliers,
                self.color_outliers as f64 / n * 100.0,
                tol.color_outlier_fraction * 100.0
            ));
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs.join("; "))
        }
    }
}

/// RGBA8 bytes of a render.
pub fn rgba_bytes(pixels: &[PixelOut]) -> Vec<u8> {
    pixels.iter().flat_map(|p| p.color.to_le_bytes()).collect()
}

/// Writes `<stem>-reference.png`, `<stem>-actual.png` and `<stem>-diff.png` (|Δ| × 8) under `dir`
/// and returns their paths.
pub fn write_diff_images(
    dir: &Path,
    stem: &str,
    width: u32,
    height: u32,
    reference: &[PixelOut],
    actual: &[PixelOut],
) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let r = rgba_bytes(reference);
    let a = rgba_bytes(actual);
    let d: Vec<u8> = r
        .chunks(4)
        .zip(a.chunks(4))
        .flat_map(|(x, y)| {
            let c = |i: usize| (x[i].abs_diff(y[i]) as u32 * 8).min(255) as u8;
            [c(0), c(1), c(2), 255u8]
        })
        .collect();
    let mut out = Vec::new();
    for (name, bytes) in [("reference", r), ("actual", a), ("diff", d)] {
        let p = dir.join(format!("{stem}-{name}.png"));
        image::save_buffer(&p, &bytes, width, height, image::ExtendedColorType::Rgba8)
            .map_err(std::io::Error::other)?;
        out.push(p);
    }
    Ok(out)
}

/// Step statistics of one frame's pixels, for the benchmark rows and the viewer's
/// stats: steps are cell visits plus brick skips.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    pub mean: f64,
    pub max: u32,
    pub shadow_mean: f64,
    /// Max over pixels of the pixel's shadow steps (a pixel traces at most two shadow rays).
    pub shadow_max: u32,
    pub reflect_mean: f64,
    pub reflect_max: u32,
    pub shadow_rays: f64,
    pub reflect_rays: f64,
}

impl StepStats {
    pub fn of(pixels: &[PixelOut]) -> StepStats {
        let n = pixels.len().max(1) as f64;
        let mut st = StepStats::default();
        let (mut sum, mut ss, mut rs, mut sr, mut rr) = (0u64, 0u64, 0u64, 0u64, 0u64);
        for p in pixels {
            sum += p.steps as u64;
            st.max = st.max.max(p.steps);
            ss += p.shadow_steps as u64;
            rs += p.reflect_steps as u64;
            st.shadow_max = st.shadow_max.max(p.shadow_steps);
            st.reflect_max = st.reflect_max.max(p.reflect_steps);
            sr += (p.secondary_rays & 0xFFFF) as u64;
            rr += (p.secondary_rays >> 16) as u64;
        }
        st.mean = sum as f64 / n;
        st.shadow_mean = ss as f64 / sr.max(1) as f64;
        st.reflect_mean = rs as f64 / rr.max(1) as f64;
        st.shadow_rays = sr as f64 / n;
        st.reflect_rays = rr as f64 / n;
        st
    }
}
