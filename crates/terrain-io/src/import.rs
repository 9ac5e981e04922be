//! Import: greyscale PNG heightmaps and `.npy` volumes into worlds (saved as imported world files,
//! which store every chunk; see [`crate::worldfile`]).
//!
//! Heightmaps ([`heightmap`]): an 8- or 16-bit greyscale PNG (grey stored as RGB(A) with equal
//! channels is accepted too; alpha is ignored). Pixel `(i, j)` lies at world `(i, j) ·
//! horizontal_scale` (x, z), its height is `base + value / max · height_scale` voxels (`max` = 255 or
//! 65535) and heights between pixels are bilinear. The density is the clamped signed vertical
//! distance `clamp(0.5 + 0.5 · (h − y), 0, 1)` at iso 0.5, so the iso crossing along y lies exactly at
//! `h` after the ray caster's (and the mesher's) linear interpolation. The world is one chunk high:
//! the chunk size is chosen so that the highest point plus one layer of air fits (or given). The
//! world covers whole chunks: samples past the image (the +x and +z sides) are air
//! ([`HeightmapLayout`] says how much padding that is).
//!
//! Volumes ([`npy`]): a NumPy `.npy` file (format 1.0, 2.0 or 3.0; little- or big-endian f32, f16,
//! u8 or u16; C or Fortran order; any shape: axes of length 1 beyond the third are dropped, fewer
//! than three axes are padded with length-1 axes). `axes` names the world axis of each array axis
//! (default `xyz`: `vol[x, y, z]`, y up). Densities are the values themselves (solid where
//! `value ≥ iso`, or `value ≤ iso` with `invert`), surrounded by one sample of air on every side so
//! the surface is closed; NaN and infinite values are rejected naming the first offending index.
//! [`check_iso`] refuses an iso value that leaves every sample solid or every sample air (the
//! command line calls it before importing).

use std::path::Path;

use rayon::prelude::*;

use terrain_core::config::Precision;
use terrain_core::world::{
    chunk_from_samples, quantize, store_sample, words_for, Chunk, ChunkCoord, World, WorldDesc,
};

/// Most samples an imported world may hold (about 16 GiB at f32), so a typo in a scale fails
/// cleanly instead of exhausting memory.
pub const MAX_IMPORT_SAMPLES: u64 = 4 << 30;

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a PNG file")]
    NotPng { path: String },
    #[error("{path}: cannot decode the PNG: {detail}")]
    Png { path: String, detail: String },
    #[error("{path} is a colour image ({kind}); heightmaps must be 8- or 16-bit greyscale")]
    NotGrey { path: String, kind: String },
    #[error("{path} is not a .npy file: {detail}")]
    NotNpy { path: String, detail: String },
    #[error("{path}: the .npy header is not valid: {detail}")]
    NpyHeader { path: String, detail: String },
    #[error("{path}: dtype `{descr}` is not supported (use float32, float16, uint8 or uint16)")]
    Dtype { path: String, descr: String },
    #[error("{path} is truncated: shape {shape:?} needs {expected} bytes of data, the file has {actual}")]
    Truncated {
        path: String,
        shape: Vec<u64>,
        expected: u64,
        actual: u64,
    },
    #[error("{path}: {actual} bytes of data, {expected} expected for shape {shape:?}")]
    Length {
        path: String,
        shape: Vec<u64>,
        expected: u64,
        actual: u64,
    },
    #[error("{path}: sample {index:?} is {value}; volumes must hold finite values only")]
    NotFinite {
        path: String,
        index: Vec<u64>,
        value: f32,
    },
    #[error("invalid import option: {0}")]
    Option(String),
    #[error("{path}: {detail}")]
    DoesNotFit { path: String, detail: String },
}

/// Heightmap import settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightmapOptions {
    /// Voxels of height of a white pixel above a black one.
    pub height_scale: f32,
    /// Voxels between neighbouring pixels (x and z).
    pub horizontal_scale: f32,
    /// Height of a black pixel (voxels), so the ground has a floor.
    pub base: f32,
    /// Voxels per chunk edge; `None`: the smallest multiple of 8 (at least 16) that fits the terrain.
    pub chunk_size: Option<u32>,
    pub precision: Precision,
}

impl Default for HeightmapOptions {
    fn default() -> Self {
        HeightmapOptions {
            height_scale: 64.0,
            horizontal_scale: 1.0,
            base: 1.0,
            chunk_size: None,
            precision: Precision::F32,
        }
    }
}

/// Volume import settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NpyOptions {
    /// The surface value.
    pub iso: f32,
    /// Solid where `value ≤ iso` (signed distance fields: negative inside) instead of `≥`.
    pub invert: bool,
    /// World axis (0 = x, 1 = y up, 2 = z) of each array axis.
    pub axes: [usize; 3],
    /// Voxels per chunk edge; `None`: the smallest multiple of 8 (at least 16) that fits.
    pub chunk_size: Option<u32>,
    pub precision: Precision,
}

impl Default for NpyOptions {
    fn default() -> Self {
        NpyOptions {
            iso: 0.5,
            invert: false,
            axes: [0, 1, 2],
            chunk_size: None,
            precision: Precision::F32,
        }
    }
}

/// Parses an axis order such as `xyz` or `zyx` (world axis of each array axis).
pub fn parse_axes(s: &str) -> Result<[usize; 3], ImportError> {
    let bad = || ImportError::Option(format!("--axes `{s}` must be a permutation of xyz"));
    let v: Vec<usize> = s
        .chars()
        .map(|c| match c.to_ascii_lowercase() {
            'x' => Ok(0),
            'y' => Ok(1),
            'z' => Ok(2),
            _ => Err(bad()),
        })
        .collect::<Result<_, _>>()?;
    if v.len() != 3 || (0..3).any(|a| !v.contains(&a)) {
        return Err(bad());
    }
    Ok([v[0], v[1], v[2]])
}

fn read(path: &Path) -> Result<Vec<u8>, ImportError> {
    std::fs::read(path).map_err(|source| ImportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// The chunk size that fits `height` samples of terrain (0..=height) under one layer of air.
fn fit_chunk_size(
    need: u32,
    given: Option<u32>,
    path: &str,
    what: &str,
) -> Result<u32, ImportError> {
    match given {
        Some(n) if !(2..=256).contains(&n) => Err(ImportError::Option(format!(
            "chunk size {n} outside 2..=256"
        ))),
        Some(n) if n < need => Err(ImportError::DoesNotFit {
            path: path.into(),
            detail: format!("{what} needs a chunk size of at least {need}, {n} was given"),
        }),
        Some(n) => Ok(n),
        None if need > 256 => Err(ImportError::DoesNotFit {
            path: path.into(),
            detail: format!(
                "{what} needs a chunk size of {need}, but worlds are one chunk of at most 256 \
                 voxels high"
            ),
        }),
        None => Ok(need.max(16).next_multiple_of(8).min(256)),
    }
}

/// Builds a `cw × cd` chunk world from `f(world_sample) -> density`, in parallel over chunks.
fn build_world(
    desc: WorldDesc,
    cw: u32,
    cd: u32,
    path: &str,
    f: impl Fn([i32; 3]) -> f32 + Sync,
) -> Result<World, ImportError> {
    if !(1..=4096).contains(&cw) || !(1..=4096).contains(&cd) {
        return Err(ImportError::DoesNotFit {
            path: path.into(),
            detail: format!("the world would be {cw}×{cd} chunks; each side must be 1..=4096"),
        });
    }
    let n = desc.chunk_size as i32;
    let s = n as usize + 1;
    let total = cw as u64 * cd as u64 * (s as u64).pow(3);
    if total > MAX_IMPORT_SAMPLES {
        return Err(ImportError::DoesNotFit {
            path: path.into(),
            detail: format!(
                "the world would hold {total} samples ({cw}×{cd} chunks of {n}³), more than \
                 {MAX_IMPORT_SAMPLES}; use a smaller scale"
            ),
        });
    }
    let mut world = World::new(desc).map_err(|e| ImportError::Option(e.to_string()))?;
    let coords: Vec<ChunkCoord> = (0..cd as i32)
        .flat_map(|z| (0..cw as i32).map(move |x| ChunkCoord { x, z }))
        .collect();
    let p = desc.precision;
    let chunks: Vec<Chunk> = coords
        .par_iter()
        .map(|&c| {
            let mut samples = vec![0u32; words_for(p, s * s * s)];
            let mut first = None;
            let mut uniform = true;
            for z in 0..s {
                for y in 0..s {
                    for x in 0..s {
                        let w = [c.x * n + x as i32, y as i32, c.z * n + z as i32];
                        let v = quantize(p, f(w));
                        match first {
                            None => first = Some(v),
                            Some(a) if a.to_bits() != v.to_bits() => uniform = false,
                            _ => {}
                        }
                        store_sample(p, &mut samples, x + s * (y + s * z), v);
                    }
                }
            }
            chunk_from_samples(&desc, c, samples, uniform.then(|| first.unwrap_or(0.0)))
        })
        .collect();
    for c in chunks {
        world
            .try_insert_chunk(c)
            .map_err(|e| ImportError::DoesNotFit {
                path: path.into(),
                detail: e.to_string(),
            })?;
    }
    Ok(world)
}

/// A decoded heightmap: values in [0, 1], row-major (`z` rows of `x` pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct Heightmap {
    pub width: u32,
    pub height: u32,
    pub bits: u32,
    pub values: Vec<f32>,
}

/// Decodes an 8- or 16-bit greyscale PNG.
pub fn read_heightmap(path: &Path) -> Result<Heightmap, ImportError> {
    let p = path.display().to_string();
    let bytes = read(path)?;
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Err(ImportError::NotPng { path: p });
    }
    let img =
        image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| {
            ImportError::Png {
                path: p.clone(),
                detail: e.to_string(),
            }
        })?;
    use image::DynamicImage as D;
    let (width, height) = (img.width(), img.height());
    let (bits, values): (u32, Vec<f32>) = match &img {
        D::ImageLuma8(_) | D::ImageLumaA8(_) => (
            8,
            img.to_luma8()
                .pixels()
                .map(|q| q.0[0] as f32 / 255.0)
                .collect(),
        ),
        D::ImageLuma16(_) | D::ImageLumaA16(_) => (
            16,
            img.to_luma16()
                .pixels()
                .map(|q| q.0[0] as f32 / 65535.0)
                .collect(),
        ),
        D::ImageRgb8(_) | D::ImageRgba8(_) | D::ImageRgb16(_) | D::ImageRgba16(_) => {
            let bits = if matches!(img, D::ImageRgb8(_) | D::ImageRgba8(_)) {
                8
            } else {
                16
            };
            let rgb = img.to_rgb16();
            if rgb.pixels().any(|q| q.0[0] != q.0[1] || q.0[1] != q.0[2]) {
                return Err(ImportError::NotGrey {
                    path: p,
                    kind: format!("{:?}", img.color()),
                });
            }
            (
                bits,
                rgb.pixels().map(|q| q.0[0] as f32 / 65535.0).collect(),
            )
        }
        other => {
            return Err(ImportError::NotGrey {
                path: p,
                kind: format!("{:?}", other.color()),
            })
        }
    };
    Ok(Heightmap {
        width,
        height,
        bits,
        values,
    })
}

/// Bilinear height (in [0, 1] units) at pixel coordinates `(u, v)`, clamped to the image.
fn bilinear(h: &Heightmap, u: f64, v: f64) -> f64 {
    let (w, d) = (h.width as usize, h.height as usize);
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (d - 1) as f64);
    let (i, j) = (
        (u.floor() as usize).min(w - 1),
        (v.floor() as usize).min(d - 1),
    );
    let (i1, j1) = ((i + 1).min(w - 1), (j + 1).min(d - 1));
    let (fu, fv) = (u - i as f64, v - j as f64);
    let at = |i: usize, j: usize| h.values[i + w * j] as f64;
    let a = at(i, j) + (at(i1, j) - at(i, j)) * fu;
    let b = at(i, j1) + (at(i1, j1) - at(i, j1)) * fu;
    a + (b - a) * fv
}

/// Where a heightmap lands in chunks: the world covers whole chunks, and the samples past the
/// image (on the +x and +z sides only: pixel (0, 0) is at the world origin) are air.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeightmapLayout {
    pub chunk_size: u32,
    pub chunks: [u32; 2],
    /// Voxels (x, z) the image covers: `(pixels − 1) · horizontal_scale` (a 1-pixel side covers
    /// one pixel spacing).
    pub covered: [f64; 2],
    /// Air padding (x on the +x side, z on the +z side) in voxels, and the same in pixels.
    pub padding_voxels: [f64; 2],
    pub padding_pixels: [f64; 2],
}

impl HeightmapLayout {
    /// One line for the user: how much air padding was added, and on which sides.
    pub fn padding_message(&self) -> String {
        let px = |v: f64| {
            if (v - v.round()).abs() < 1e-6 {
                format!("{}", v.round())
            } else {
                format!("{v:.1}")
            }
        };
        let [cw, cd] = self.chunks;
        let n = self.chunk_size;
        if self.padding_voxels.iter().all(|&v| v < 1e-6) {
            return format!("heightmap fills {cw}x{cd} chunks of {n} exactly: no padding added");
        }
        let mut sides = Vec::new();
        for (k, side) in ["+x (right, last column)", "+z (bottom, last row)"]
            .iter()
            .enumerate()
        {
            if self.padding_voxels[k] >= 1e-6 {
                sides.push(format!(
                    "{} pixels ({} voxels) on the {side} side",
                    px(self.padding_pixels[k]),
                    px(self.padding_voxels[k])
                ));
            }
        }
        format!(
            "heightmap padded with air to whole chunks ({cw}x{cd} chunks of {n}): {}; none on the \
             -x/-z sides",
            sides.join(", ")
        )
    }

    /// Whether world sample `(x, z)` lies on the image (else it is padding).
    fn on_image(&self, x: i32, z: i32) -> bool {
        let eps = 1e-9;
        (x as f64) <= self.covered[0] + eps && (z as f64) <= self.covered[1] + eps
    }
}

fn check_heightmap_options(o: &HeightmapOptions) -> Result<(), ImportError> {
    let finite_pos = |v: f32| v.is_finite() && v > 0.0;
    if !finite_pos(o.height_scale) {
        return Err(ImportError::Option(format!(
            "height scale {} must be a positive number of voxels",
            o.height_scale
        )));
    }
    if !(finite_pos(o.horizontal_scale) && o.horizontal_scale <= 1024.0) {
        return Err(ImportError::Option(format!(
            "horizontal scale {} must be in (0, 1024] voxels per pixel",
            o.horizontal_scale
        )));
    }
    if !(o.base.is_finite() && o.base >= 0.0) {
        return Err(ImportError::Option(format!("base {} must be ≥ 0", o.base)));
    }
    Ok(())
}

/// The layout of a `width × height` pixel heightmap imported with `o` (checks the options; `path`
/// names the file in errors).
pub fn heightmap_layout(
    width: u32,
    height: u32,
    o: &HeightmapOptions,
    path: &str,
) -> Result<HeightmapLayout, ImportError> {
    check_heightmap_options(o)?;
    let top = o.base + o.height_scale;
    let need = (top.ceil() as u32).saturating_add(1);
    let n = fit_chunk_size(
        need,
        o.chunk_size,
        path,
        &format!("terrain up to {top} voxels high"),
    )?;
    let hs = o.horizontal_scale as f64;
    let covered = |px: u32| (px.max(2) - 1) as f64 * hs;
    let extent = |px: u32| (covered(px).ceil() as u64).max(1);
    let chunks = |vox: u64| vox.div_ceil(n as u64).min(u32::MAX as u64) as u32;
    let (cw, cd) = (chunks(extent(width)), chunks(extent(height)));
    let covered = [covered(width), covered(height)];
    let padding_voxels = [
        (cw as f64 * n as f64 - covered[0]).max(0.0),
        (cd as f64 * n as f64 - covered[1]).max(0.0),
    ];
    Ok(HeightmapLayout {
        chunk_size: n,
        chunks: [cw, cd],
        covered,
        padding_voxels,
        padding_pixels: [padding_voxels[0] / hs, padding_voxels[1] / hs],
    })
}

/// Imports a greyscale PNG heightmap (see the module docs).
pub fn heightmap(path: &Path, o: &HeightmapOptions) -> Result<World, ImportError> {
    let p = path.display().to_string();
    // The options first: a bad scale fails before the file is read.
    check_heightmap_options(o)?;
    let hm = read_heightmap(path)?;
    let layout = heightmap_layout(hm.width, hm.height, o, &p)?;
    let [cw, cd] = layout.chunks;
    let desc = WorldDesc {
        chunk_size: layout.chunk_size,
        precision: o.precision,
        iso: 0.5,
    };
    let hs = o.horizontal_scale as f64;
    let (base, scale) = (o.base as f64, o.height_scale as f64);
    build_world(desc, cw, cd, &p, |w| {
        if !layout.on_image(w[0], w[2]) {
            // Padding to whole chunks: air (0 < iso 0.5) all the way up.
            return 0.0;
        }
        let h = base + scale * bilinear(&hm, w[0] as f64 / hs, w[2] as f64 / hs);
        (0.5 + 0.5 * (h - w[1] as f64)).clamp(0.0, 1.0) as f32
    })
}

/// A parsed `.npy` array, converted to f32 in C order of its (squeezed, padded) 3-D shape.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// The shape as stored in the file.
    pub file_shape: Vec<u64>,
    pub descr: String,
    /// Three axes (see the module docs).
    pub shape: [usize; 3],
    pub values: Vec<f32>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Dtype {
    F32,
    F16,
    U8,
    U16,
}

/// The values of a Python dict literal as the .npy header writes them.
#[derive(Debug, PartialEq)]
enum PyValue {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
}

fn parse_py_dict(s: &str) -> Result<Vec<(String, PyValue)>, String> {
    let b = s.trim().as_bytes();
    let mut i = 0;
    let skip = |i: &mut usize| {
        while *i < b.len() && (b[*i] as char).is_ascii_whitespace() {
            *i += 1;
        }
    };
    let expect = |i: &mut usize, c: u8| -> Result<(), String> {
        skip(i);
        if b.get(*i) == Some(&c) {
            *i += 1;
            Ok(())
        } else {
            Err(format!("expected `{}` at byte {}", c as char, *i))
        }
    };
    let string = |i: &mut usize| -> Result<String, String> {
        skip(i);
        let q = *b.get(*i).ok_or("unexpected end")?;
        if q != b'\'' && q != b'"' {
            return Err(format!("expected a string at byte {}", *i));
        }
        let start = *i + 1;
        let end = b[start..]
            .iter()
            .position(|&c| c == q)
            .ok_or("unterminated string")?
            + start;
        *i = end + 1;
        Ok(String::from_utf8_lossy(&b[start..end]).into_owned())
    };
    expect(&mut i, b'{')?;
    let mut out = Vec::new();
    loop {
        skip(&mut i);
        if b.get(i) == Some(&b'}') {
            break;
        }
        let key = string(&mut i)?;
        expect(&mut i, b':')?;
        skip(&mut i);
        let v = match b.get(i) {
            Some(b'\'') | Some(b'"') => PyValue::Str(string(&mut i)?),
            Some(b'(') => {
                i += 1;
                let mut dims = Vec::new();
                loop {
                    skip(&mut i);
                    match b.get(i) {
                        Some(b')') => {
                            i += 1;
                            break;
                        }
                        Some(b',') => i += 1,
                        Some(c) if c.is_ascii_digit() => {
                            let st = i;
                            while i < b.len() && b[i].is_ascii_digit() {
                                i += 1;
                            }
                            // Python 2 era files may write `3L`.
                            if b.get(i) == Some(&b'L') {
                                i += 1;
                            }
                            let t = std::str::from_utf8(&b[st..i])
                                .unwrap_or("")
                                .trim_end_matches('L');
                            dims.push(t.parse::<u64>().map_err(|e| format!("shape: {e}"))?);
                        }
                        _ => return Err(format!("bad shape tuple at byte {i}")),
                    }
                }
                PyValue::Tuple(dims)
            }
            _ if b[i..].starts_with(b"True") => {
                i += 4;
                PyValue::Bool(true)
            }
            _ if b[i..].starts_with(b"False") => {
                i += 5;
                PyValue::Bool(false)
            }
            _ => return Err(format!("unsupported value for `{key}` at byte {i}")),
        };
        out.push((key, v));
        skip(&mut i);
        match b.get(i) {
            Some(b',') => i += 1,
            Some(b'}') => break,
            _ => return Err(format!("expected `,` or `}}` at byte {i}")),
        }
    }
    Ok(out)
}

/// Parses a `.npy` file's bytes (see the module docs for what is accepted).
pub fn parse_npy(bytes: &[u8], path: &str) -> Result<NpyArray, ImportError> {
    let not = |d: &str| ImportError::NotNpy {
        path: path.into(),
        detail: d.into(),
    };
    let header = |d: String| ImportError::NpyHeader {
        path: path.into(),
        detail: d,
    };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(not("no \\x93NUMPY magic"));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (len, start): (usize, usize) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(not(&format!("unsupported format version {major}.{minor}"))),
    };
    let end = start
        .checked_add(len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            header(format!(
                "the header claims {len} bytes, the file is shorter"
            ))
        })?;
    let text = std::str::from_utf8(&bytes[start..end]).map_err(|e| header(e.to_string()))?;
    let dict = parse_py_dict(text).map_err(header)?;
    let get = |k: &str| dict.iter().find(|(key, _)| key == k).map(|(_, v)| v);
    let descr = match get("descr") {
        Some(PyValue::Str(s)) => s.clone(),
        _ => return Err(header("no `descr` string".into())),
    };
    let fortran = match get("fortran_order") {
        Some(PyValue::Bool(b)) => *b,
        _ => return Err(header("no `fortran_order` flag".into())),
    };
    let file_shape = match get("shape") {
        Some(PyValue::Tuple(t)) => t.clone(),
        _ => return Err(header("no `shape` tuple".into())),
    };
    let (big, dtype) = match descr.as_str() {
        "<f4" => (false, Dtype::F32),
        ">f4" => (true, Dtype::F32),
        "<f2" => (false, Dtype::F16),
        ">f2" => (true, Dtype::F16),
        "|u1" | "<u1" | ">u1" | "u1" => (false, Dtype::U8),
        "<u2" => (false, Dtype::U16),
        ">u2" => (true, Dtype::U16),
        _ => {
            return Err(ImportError::Dtype {
                path: path.into(),
                descr,
            })
        }
    };
    let item = match dtype {
        Dtype::F32 => 4,
        Dtype::F16 | Dtype::U16 => 2,
        Dtype::U8 => 1,
    };
    let count = file_shape
        .iter()
        .try_fold(1u64, |a, &d| a.checked_mul(d))
        .filter(|&c| c <= MAX_IMPORT_SAMPLES)
        .ok_or_else(|| header(format!("shape {file_shape:?} is too large")))?;
    if count == 0 {
        return Err(ImportError::DoesNotFit {
            path: path.into(),
            detail: format!("shape {file_shape:?} holds no samples"),
        });
    }
    let data = &bytes[end..];
    let expected = count * item;
    if (data.len() as u64) < expected {
        return Err(ImportError::Truncated {
            path: path.into(),
            shape: file_shape,
            expected,
            actual: data.len() as u64,
        });
    }
    if data.len() as u64 != expected {
        return Err(ImportError::Length {
            path: path.into(),
            shape: file_shape,
            expected,
            actual: data.len() as u64,
        });
    }
    // Squeeze: drop length-1 axes while there are more than three; pad to three.
    let mut kept: Vec<usize> = (0..file_shape.len()).collect();
    while kept.len() > 3 {
        match kept.iter().position(|&a| file_shape[a] == 1) {
            Some(i) => {
                kept.remove(i);
            }
            None => {
                return Err(ImportError::DoesNotFit {
                    path: path.into(),
                    detail: format!(
                        "shape {file_shape:?} has {} axes longer than 1; a volume has at most 3",
                        kept.len()
                    ),
                })
            }
        }
    }
    let mut shape = [1usize; 3];
    for (k, &a) in kept.iter().enumerate() {
        shape[k] = file_shape[a] as usize;
    }
    // Element strides of the file's axes in its storage order.
    let nd = file_shape.len();
    let mut stride = vec![1u64; nd];
    if fortran {
        for a in 1..nd {
            stride[a] = stride[a - 1] * file_shape[a - 1];
        }
    } else {
        for a in (0..nd.saturating_sub(1)).rev() {
            stride[a] = stride[a + 1] * file_shape[a + 1];
        }
    }
    let kstride: Vec<u64> = (0..3)
        .map(|k| kept.get(k).map_or(0, |&a| stride[a]))
        .collect();
    let read = |e: usize| -> f32 {
        let o = e * item as usize;
        let b = &data[o..o + item as usize];
        match (dtype, big) {
            (Dtype::F32, false) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            (Dtype::F32, true) => f32::from_be_bytes([b[0], b[1], b[2], b[3]]),
            (Dtype::F16, false) => half::f16::from_le_bytes([b[0], b[1]]).to_f32(),
            (Dtype::F16, true) => half::f16::from_be_bytes([b[0], b[1]]).to_f32(),
            (Dtype::U8, _) => b[0] as f32,
            (Dtype::U16, false) => u16::from_le_bytes([b[0], b[1]]) as f32,
            (Dtype::U16, true) => u16::from_be_bytes([b[0], b[1]]) as f32,
        }
    };
    let mut values = Vec::with_capacity(count as usize);
    for i in 0..shape[0] {
        for j in 0..shape[1] {
            for k in 0..shape[2] {
                let e = i as u64 * kstride[0] + j as u64 * kstride[1] + k as u64 * kstride[2];
                let v = read(e as usize);
                if !v.is_finite() {
                    // Report the index in the file's own axes.
                    let mut index = vec![0u64; nd];
                    for (q, &a) in kept.iter().enumerate() {
                        index[a] = [i, j, k][q] as u64;
                    }
                    return Err(ImportError::NotFinite {
                        path: path.into(),
                        index,
                        value: v,
                    });
                }
                values.push(v);
            }
        }
    }
    Ok(NpyArray {
        file_shape,
        descr,
        shape,
        values,
    })
}

/// Reads and parses a `.npy` file.
pub fn read_npy(path: &Path) -> Result<NpyArray, ImportError> {
    parse_npy(&read(path)?, &path.display().to_string())
}

/// Imports a `.npy` volume (see the module docs).
pub fn npy(path: &Path, o: &NpyOptions) -> Result<World, ImportError> {
    let p = path.display().to_string();
    if !o.iso.is_finite() {
        return Err(ImportError::Option(format!("iso {} is not finite", o.iso)));
    }
    let mut seen = [false; 3];
    for &a in &o.axes {
        if a > 2 || std::mem::replace(&mut seen[a], true) {
            return Err(ImportError::Option(format!(
                "axes {:?} must be a permutation of x, y, z",
                o.axes
            )));
        }
    }
    let arr = read_npy(path)?;
    check_iso(&arr, o, &p)?;
    volume(&arr, o, &p)
}

/// Refuses an iso value that does not cut the data: outside its range, so that every sample
/// would be solid (the import is a filled box) or every sample air (an empty world). [`npy`] (the
/// command line and the viewer's drag-and-drop) checks it; `volume` itself builds both (tests and
/// tools make such worlds on purpose). Data that the precision cannot store is left to `volume` to
/// explain.
pub fn check_iso(arr: &NpyArray, o: &NpyOptions, what: &str) -> Result<(), ImportError> {
    if !o.iso.is_finite() {
        return Err(ImportError::Option(format!("iso {} is not finite", o.iso)));
    }
    let sign = if o.invert { -1.0f32 } else { 1.0 };
    let iso = o.iso * sign + 0.0;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &v in &arr.values {
        lo = lo.min(v * sign);
        hi = hi.max(v * sign);
    }
    let p = o.precision;
    if matches!(p, Precision::U8 | Precision::U16)
        && (lo < 0.0 || hi > 1.0 || !(iso > 0.0 && iso <= 1.0))
    {
        return Ok(());
    }
    // Some samples solid, some air (as stored).
    let qiso = quantize(p, iso);
    let (raw_lo, raw_hi) = if o.invert { (-hi, -lo) } else { (lo, hi) };
    let all_solid = quantize(p, lo) >= qiso;
    let all_air = quantize(p, hi) < qiso;
    if all_solid || all_air {
        let rule = if o.invert {
            "value ≤ iso"
        } else {
            "value ≥ iso"
        };
        return Err(ImportError::DoesNotFit {
            path: what.into(),
            detail: format!(
                "iso {} makes the volume entirely {} (solid where {rule}; the data spans \
                 [{raw_lo}, {raw_hi}]{}); choose an iso inside the data range",
                o.iso,
                if all_solid { "solid" } else { "empty" },
                if p == Precision::F32 {
                    String::new()
                } else {
                    format!(", as stored at {}", p.label())
                }
            ),
        });
    }
    Ok(())
}

/// Builds the world of an already parsed volume (`what` names it in errors).
pub fn volume(arr: &NpyArray, o: &NpyOptions, what: &str) -> Result<World, ImportError> {
    let sign = if o.invert { -1.0f32 } else { 1.0 };
    // `+ 0.0` turns the −0 of an inverted 0 into +0.
    let iso = o.iso * sign + 0.0;
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &v in &arr.values {
        lo = lo.min(v * sign);
        hi = hi.max(v * sign);
    }
    // World extent of each world axis (array axis `a` goes to world axis `o.axes[a]`).
    let mut ext = [1usize; 3];
    for a in 0..3 {
        ext[o.axes[a]] = arr.shape[a];
    }
    let p = o.precision;
    // Air around the volume: below both the data and the iso value.
    let air = match p {
        Precision::F32 | Precision::F16 => lo.min(iso) - (iso.abs() * 0.01).max(1.0),
        Precision::U8 | Precision::U16 => 0.0,
    };
    match p {
        Precision::U8 | Precision::U16 if lo < 0.0 || hi > 1.0 || !(iso > 0.0 && iso <= 1.0) => {
            return Err(ImportError::DoesNotFit {
                path: what.into(),
                detail: format!(
                    "{} storage holds values in [0, 1] with iso in (0, 1]; the volume spans \
                     [{lo}, {hi}] with iso {iso} (use f32 or f16)",
                    p.label()
                ),
            })
        }
        Precision::F16 if hi.abs().max(lo.abs()).max(air.abs()) > 65504.0 => {
            return Err(ImportError::DoesNotFit {
                path: what.into(),
                detail: format!(
                    "values up to {} do not fit f16 (use f32)",
                    hi.abs().max(lo.abs())
                ),
            })
        }
        _ => {}
    }
    let qiso = quantize(p, iso);
    if quantize(p, air) >= qiso {
        return Err(ImportError::DoesNotFit {
            path: what.into(),
            detail: format!(
                "no {} value lies below iso {iso} to surround the volume with",
                p.label()
            ),
        });
    }
    // One sample of air on each side: samples 0 and ext + 1.
    let need = ext[1] as u32 + 1;
    let n = fit_chunk_size(
        need,
        o.chunk_size,
        what,
        &format!("a volume {} samples high (world y)", ext[1]),
    )?;
    let chunks = |e: usize| ((e as u64 + 1).div_ceil(n as u64)).min(u32::MAX as u64) as u32;
    let desc = WorldDesc {
        chunk_size: n,
        precision: p,
        iso,
    };
    let sh = arr.shape;
    build_world(desc, chunks(ext[0]), chunks(ext[2]), what, |w| {
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let c = w[o.axes[a]] - 1;
            if c < 0 || c as usize >= sh[a] {
                return air;
            }
            idx[a] = c as usize;
        }
        arr.values[idx[2] + sh[2] * (idx[1] + sh[1] * idx[0])] * sign
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heightmap_padding_is_air_and_reported() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("white.png");
        image::GrayImage::from_pixel(10, 6, image::Luma([255u8]))
            .save(&png)
            .unwrap();
        let o = HeightmapOptions {
            height_scale: 8.0,
            chunk_size: Some(16),
            ..Default::default()
        };
        let w = heightmap(&png, &o).unwrap();
        assert_eq!(w.chunk_count(), 1);
        let iso = w.desc.iso;
        // On the image: ground up to 9 voxels (base 1 + 8).
        assert!(w.sample([9, 4, 5]).unwrap() >= iso);
        assert!(w.sample([0, 4, 0]).unwrap() >= iso);
        // Past the last column (x > 9) and the last row (z > 5): air from the bottom up.
        for p in [[10, 0, 2], [16, 4, 2], [3, 0, 6], [3, 4, 16], [12, 1, 12]] {
            assert!(w.sample(p).unwrap() < iso, "padding at {p:?} is not air");
        }
        let l = heightmap_layout(10, 6, &o, "white.png").unwrap();
        assert_eq!(l.padding_voxels, [7.0, 11.0]);
        let m = l.padding_message();
        assert!(
            m.contains("7 pixels (7 voxels) on the +x")
                && m.contains("11 pixels (11 voxels) on the +z"),
            "{m}"
        );
        // Half a voxel per pixel: pixels are twice the voxels.
        let half = HeightmapOptions {
            horizontal_scale: 0.5,
            ..o
        };
        let l = heightmap_layout(21, 33, &half, "x").unwrap();
        assert_eq!(l.padding_pixels, [12.0, 0.0]);
        assert!(
            !l.padding_message().contains("+z"),
            "{}",
            l.padding_message()
        );
        let exact = heightmap_layout(17, 17, &o, "x").unwrap();
        assert!(exact.padding_message().contains("no padding"));
    }

    fn vol(values: Vec<f32>) -> NpyArray {
        NpyArray {
            file_shape: vec![values.len() as u64, 1, 1],
            descr: "<f4".into(),
            shape: [values.len(), 1, 1],
            values,
        }
    }

    #[test]
    fn iso_values_outside_the_data_are_refused() {
        let a = vol(vec![0.0, 0.25, 1.0, 0.5]);
        let o = |iso: f32, invert: bool| NpyOptions {
            iso,
            invert,
            ..Default::default()
        };
        for (iso, invert, what) in [
            (5.0, false, "entirely empty"),
            (1.5, false, "entirely empty"),
            (0.0, false, "entirely solid"),
            (-1.0, false, "entirely solid"),
            (1.0, true, "entirely solid"),
            (-0.5, true, "entirely empty"),
        ] {
            let e = check_iso(&a, &o(iso, invert), "v.npy")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(what) && e.contains("[0, 1]") && e.contains("v.npy"),
                "iso {iso} invert {invert}: {e}"
            );
        }
        for (iso, invert) in [(1.0, false), (0.3, false), (0.0, true), (0.9, true)] {
            check_iso(&a, &o(iso, invert), "v.npy").unwrap();
            volume(&a, &o(iso, invert), "v.npy").unwrap();
        }
        // As stored: u8 rounds iso 0.001 to 0, at or below every value.
        let q = NpyOptions {
            precision: Precision::U8,
            ..o(0.001, false)
        };
        let e = check_iso(&vol(vec![0.0, 0.0]), &q, "q")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("entirely solid") && e.contains("as stored at u8"),
            "{e}"
        );
    }
}
