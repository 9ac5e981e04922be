//! Heightmap and .npy import (fixtures written here, into temporary directories) and the surface
//! nets mesh export (closed, oriented, on the surface, readable back as glTF and OBJ).

use std::collections::HashMap;
use std::path::Path;

use terrain_core::world::{ChunkCoord, World};
use terrain_core::Precision;
use terrain_io::import::{self, HeightmapOptions, ImportError, NpyOptions};
use terrain_io::mesh::{self, Mesh};
use terrain_io::worldfile::WorldDoc;

/// The height where the density falls through the iso value in column (x, z), interpolated
/// linearly between samples as the ray caster's linear method and the mesher do.
fn crossing(w: &World, x: i32, z: i32) -> f64 {
    let iso = w.desc.iso;
    let n = w.chunk_size() as i32;
    for y in 0..n {
        let a = w.sample([x, y, z]).unwrap();
        let b = w.sample([x, y + 1, z]).unwrap();
        if a >= iso && b < iso {
            return y as f64 + ((a - iso) / (a - b)) as f64;
        }
    }
    panic!("no crossing in column {x} {z}");
}

fn write_png_l8(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]));
    img.save(path).unwrap();
}

fn write_png_l16(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
        image::Luma([f(x, y)])
    });
    img.save(path).unwrap();
}

#[test]
fn heightmap_8_bit_heights_land_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("h8.png");
    let f = |x: u32, y: u32| ((x * 7 + y * 3) % 256) as u8;
    write_png_l8(&png, 33, 33, f);
    let o = HeightmapOptions {
        height_scale: 20.0,
        ..Default::default()
    };
    let w = import::heightmap(&png, &o).unwrap();
    // 1 (base) + 20 + one air layer → 22, rounded up to a multiple of 8: 24; 32 voxels → 2×2.
    assert_eq!(w.chunk_size(), 24);
    assert_eq!(w.chunk_count(), 4);
    for (x, z) in [(0, 0), (5, 9), (16, 16), (31, 2), (24, 30)] {
        let want = 1.0 + 20.0 * f(x, z) as f64 / 255.0;
        let got = crossing(&w, x as i32, z as i32);
        assert!((got - want).abs() < 1e-4, "pixel {x} {z}: {got} vs {want}");
    }
}

#[test]
fn heightmap_16_bit_keeps_its_precision_and_scales_horizontally() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("h16.png");
    // Values an 8-bit image cannot hold.
    let f = |x: u32, y: u32| (1000 + 97 * x + 211 * y) as u16;
    write_png_l16(&png, 9, 9, f);
    let o = HeightmapOptions {
        height_scale: 100.0,
        horizontal_scale: 2.0,
        chunk_size: Some(128),
        ..Default::default()
    };
    let hm = import::read_heightmap(&png).unwrap();
    assert_eq!((hm.width, hm.height, hm.bits), (9, 9, 16));
    let w = import::heightmap(&png, &o).unwrap();
    assert_eq!(w.chunk_size(), 128);
    let h = |x: u32, z: u32| 1.0 + 100.0 * f(x, z) as f64 / 65535.0;
    for (x, z) in [(0, 0), (3, 5), (8, 8)] {
        let got = crossing(&w, 2 * x as i32, 2 * z as i32);
        assert!(
            (got - h(x, z)).abs() < 1e-4,
            "pixel {x} {z}: {got} vs {}",
            h(x, z)
        );
        assert!(
            (got - (1.0 + 100.0 * ((f(x, z) >> 8) as f64 / 255.0))).abs() > 1e-3,
            "16-bit detail survives"
        );
    }
    // Between pixels: bilinear.
    let mid = crossing(&w, 7, 7);
    let want = (h(3, 3) + h(4, 3) + h(3, 4) + h(4, 4)) / 4.0;
    assert!((mid - want).abs() < 1e-4, "{mid} vs {want}");
}

#[test]
fn heightmap_bad_input_is_explained() {
    let dir = tempfile::tempdir().unwrap();
    let rgb = dir.path().join("rgb.png");
    image::RgbImage::from_fn(4, 4, |x, _| image::Rgb([x as u8 * 40, 0, 0]))
        .save(&rgb)
        .unwrap();
    let e = import::heightmap(&rgb, &HeightmapOptions::default()).unwrap_err();
    assert!(matches!(e, ImportError::NotGrey { .. }), "{e}");
    assert!(e.to_string().contains("greyscale"), "{e}");
    // Grey stored as RGB is fine.
    let grey_rgb = dir.path().join("grey_rgb.png");
    image::RgbImage::from_fn(4, 4, |x, _| image::Rgb([x as u8 * 40; 3]))
        .save(&grey_rgb)
        .unwrap();
    assert!(import::heightmap(&grey_rgb, &HeightmapOptions::default()).is_ok());

    let txt = dir.path().join("not.png");
    std::fs::write(&txt, "hello").unwrap();
    let e = import::heightmap(&txt, &HeightmapOptions::default()).unwrap_err();
    assert!(e.to_string().contains("not a PNG"), "{e}");

    let trunc = dir.path().join("trunc.png");
    let good = dir.path().join("good.png");
    write_png_l8(&good, 32, 32, |x, y| (x ^ y) as u8);
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    let e = import::heightmap(&trunc, &HeightmapOptions::default()).unwrap_err();
    assert!(matches!(e, ImportError::Png { .. }), "{e}");

    let too_high = HeightmapOptions {
        height_scale: 300.0,
        ..Default::default()
    };
    let e = import::heightmap(&good, &too_high).unwrap_err();
    assert!(e.to_string().contains("256"), "{e}");
    let small = HeightmapOptions {
        height_scale: 40.0,
        chunk_size: Some(16),
        ..Default::default()
    };
    assert!(matches!(
        import::heightmap(&good, &small),
        Err(ImportError::DoesNotFit { .. })
    ));
    let zero = HeightmapOptions {
        height_scale: 0.0,
        ..Default::default()
    };
    assert!(matches!(
        import::heightmap(&good, &zero),
        Err(ImportError::Option(_))
    ));
    let e = import::heightmap(
        &dir.path().join("missing.png"),
        &HeightmapOptions::default(),
    );
    assert!(matches!(e, Err(ImportError::Io { .. })));
}

/// A minimal .npy writer (format 1.0, header padded to 64 bytes as NumPy does).
fn npy_bytes(descr: &str, fortran: bool, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut h = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {tuple}, }}",
        if fortran { "True" } else { "False" }
    );
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out.extend_from_slice(data);
    out
}

fn f32_le(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A sphere of radius `r` as a density `r − distance` (positive inside), shape `d³`, C order.
fn sphere(d: usize, r: f32) -> Vec<f32> {
    let c = (d as f32 - 1.0) / 2.0;
    let mut v = Vec::new();
    for i in 0..d {
        for j in 0..d {
            for k in 0..d {
                let q = [i as f32 - c, j as f32 - c, k as f32 - c];
                v.push(r - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt());
            }
        }
    }
    v
}

fn import_npy(dir: &Path, name: &str, bytes: &[u8], o: &NpyOptions) -> Result<World, ImportError> {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    import::npy(&p, o)
}

/// As `import_npy`, for volumes that are entirely solid or entirely air on purpose (`import::npy`
/// refuses them; `import::volume` builds them).
fn import_npy_uniform(dir: &Path, name: &str, bytes: &[u8], o: &NpyOptions) -> World {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    let e = import::npy(&p, o).unwrap_err();
    assert!(
        e.to_string()
            .contains("choose an iso inside the data range"),
        "{e}"
    );
    import::volume(&import::read_npy(&p).unwrap(), o, name).unwrap()
}

#[test]
fn npy_every_dtype_lands_at_its_sample() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3usize, 4, 5];
    let count = 60;
    let vals: Vec<u16> = (0..count as u16).map(|i| i * 3 + 1).collect();
    let o = NpyOptions {
        iso: 10.0,
        ..Default::default()
    };
    let cases: Vec<(&str, Vec<u8>)> = vec![
        (
            "<f4",
            vals.iter()
                .flat_map(|&v| (v as f32).to_le_bytes())
                .collect(),
        ),
        (
            ">f4",
            vals.iter()
                .flat_map(|&v| (v as f32).to_be_bytes())
                .collect(),
        ),
        (
            "<f2",
            vals.iter()
                .flat_map(|&v| half::f16::from_f32(v as f32).to_le_bytes())
                .collect(),
        ),
        ("|u1", vals.iter().map(|&v| v as u8).collect()),
        ("<u2", vals.iter().flat_map(|&v| v.to_le_bytes()).collect()),
        (">u2", vals.iter().flat_map(|&v| v.to_be_bytes()).collect()),
    ];
    for (descr, data) in cases {
        let w = import_npy(
            dir.path(),
            "v.npy",
            &npy_bytes(descr, false, &shape, &data),
            &o,
        )
        .unwrap();
        assert_eq!(w.desc.iso, 10.0);
        for i in 0..3 {
            for j in 0..4 {
                for k in 0..5 {
                    let want = vals[k + 5 * (j + 4 * i)] as f32;
                    let got = w
                        .sample([1 + i as i32, 1 + j as i32, 1 + k as i32])
                        .unwrap();
                    assert_eq!(got, want, "{descr} at {i} {j} {k}");
                }
            }
        }
        // Air all around.
        assert!(w.sample([0, 2, 2]).unwrap() < 10.0);
        assert!(w.sample([4, 2, 2]).unwrap() < 10.0);
        assert!(w.sample([2, 5, 2]).unwrap() < 10.0);
    }
}

#[test]
fn npy_orders_shapes_and_axes() {
    let dir = tempfile::tempdir().unwrap();
    let o = NpyOptions {
        iso: 0.5,
        ..Default::default()
    };
    let (a, b, c) = (2usize, 3usize, 4usize);
    let at = |i: usize, j: usize, k: usize| (i * 100 + j * 10 + k) as f32;
    let mut cdata = Vec::new();
    for i in 0..a {
        for j in 0..b {
            for k in 0..c {
                cdata.push(at(i, j, k));
            }
        }
    }
    let mut fdata = Vec::new();
    for k in 0..c {
        for j in 0..b {
            for i in 0..a {
                fdata.push(at(i, j, k));
            }
        }
    }
    let wc = import_npy(
        dir.path(),
        "c.npy",
        &npy_bytes("<f4", false, &[a, b, c], &f32_le(&cdata)),
        &o,
    )
    .unwrap();
    let wf = import_npy(
        dir.path(),
        "f.npy",
        &npy_bytes("<f4", true, &[a, b, c], &f32_le(&fdata)),
        &o,
    )
    .unwrap();
    let all = |w: &World| -> Vec<u32> {
        (0..=6)
            .flat_map(|x| (0..=5).flat_map(move |y| (0..=6).map(move |z| [x, y, z])))
            .map(|p| w.sample(p).unwrap().to_bits())
            .collect()
    };
    assert_eq!(all(&wc), all(&wf), "Fortran order reads the same volume");
    assert_eq!(wc.sample([2, 3, 4]), Some(at(1, 2, 3)));
    // Extra length-1 axes are dropped.
    let w4 = import_npy(
        dir.path(),
        "4d.npy",
        &npy_bytes("<f4", false, &[1, a, b, 1, c], &f32_le(&cdata)),
        &o,
    )
    .unwrap();
    assert_eq!(all(&w4), all(&wc));
    // 2-D and 1-D arrays are volumes one (or two) samples thick.
    let w2 = import_npy_uniform(
        dir.path(),
        "2d.npy",
        &npy_bytes("<f4", false, &[3, 2], &f32_le(&[1.0; 6])),
        &o,
    );
    assert_eq!(w2.sample([3, 2, 1]), Some(1.0));
    assert!(w2.sample([3, 2, 2]).unwrap() < 0.5);
    let w1 = import_npy_uniform(
        dir.path(),
        "1d.npy",
        &npy_bytes("<f4", false, &[5], &f32_le(&[1.0; 5])),
        &o,
    );
    assert_eq!(w1.sample([5, 1, 1]), Some(1.0));
    // Axes: array axis 0 → world z, 1 → y, 2 → x.
    let oz = NpyOptions {
        axes: import::parse_axes("zyx").unwrap(),
        ..o
    };
    let wz = import_npy(
        dir.path(),
        "c.npy",
        &npy_bytes("<f4", false, &[a, b, c], &f32_le(&cdata)),
        &oz,
    )
    .unwrap();
    assert_eq!(wz.sample([4, 3, 2]), Some(at(1, 2, 3)));
    assert!(import::parse_axes("xxy").is_err());
    assert!(import::parse_axes("xy").is_err());
    // Inverted: solid below the iso value (signed distance fields).
    let oi = NpyOptions {
        invert: true,
        iso: 0.0,
        ..o
    };
    let wi = import_npy_uniform(
        dir.path(),
        "sdf.npy",
        &npy_bytes("<f4", false, &[3, 3, 3], &f32_le(&[-1.0; 27])),
        &oi,
    );
    assert!(wi.sample([2, 2, 2]).unwrap() >= wi.desc.iso);
    assert!(wi.sample([0, 2, 2]).unwrap() < wi.desc.iso);
}

#[test]
fn npy_bad_input_is_explained() {
    let dir = tempfile::tempdir().unwrap();
    let o = NpyOptions::default();
    let mut v = vec![0.25f32; 24];
    v[13] = f32::NAN;
    let e = import_npy(
        dir.path(),
        "nan.npy",
        &npy_bytes("<f4", false, &[2, 3, 4], &f32_le(&v)),
        &o,
    )
    .unwrap_err();
    assert!(
        matches!(&e, ImportError::NotFinite { index, .. } if index == &vec![1, 0, 1]),
        "{e}"
    );
    assert!(e.to_string().contains("NaN"), "{e}");
    v[13] = f32::INFINITY;
    let e = import_npy(
        dir.path(),
        "inf.npy",
        &npy_bytes("<f4", false, &[2, 3, 4], &f32_le(&v)),
        &o,
    )
    .unwrap_err();
    assert!(e.to_string().contains("inf"), "{e}");
    let f16_inf: Vec<u8> = [0.0f32, 1.0, f32::INFINITY]
        .iter()
        .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
        .collect();
    let e = import_npy(
        dir.path(),
        "h.npy",
        &npy_bytes("<f2", false, &[3], &f16_inf),
        &o,
    )
    .unwrap_err();
    assert!(matches!(e, ImportError::NotFinite { .. }), "{e}");

    let good = npy_bytes("<f4", false, &[2, 3, 4], &f32_le(&[0.5; 24]));
    let e = import_npy(dir.path(), "t.npy", &good[..good.len() - 5], &o).unwrap_err();
    assert!(matches!(e, ImportError::Truncated { .. }), "{e}");
    assert!(e.to_string().contains("truncated"), "{e}");
    let mut long = good.clone();
    long.push(0);
    assert!(matches!(
        import_npy(dir.path(), "l.npy", &long, &o),
        Err(ImportError::Length { .. })
    ));
    let e = import_npy(
        dir.path(),
        "d.npy",
        &npy_bytes("<f8", false, &[3], &[0; 24]),
        &o,
    )
    .unwrap_err();
    assert!(
        matches!(e, ImportError::Dtype { .. }) && e.to_string().contains("<f8"),
        "{e}"
    );
    let e = import_npy(dir.path(), "x.npy", b"PK\x03\x04 a zip file, not npy", &o).unwrap_err();
    assert!(matches!(e, ImportError::NotNpy { .. }), "{e}");
    let e = import_npy(dir.path(), "hdr.npy", &good[..40], &o).unwrap_err();
    assert!(matches!(e, ImportError::NpyHeader { .. }), "{e}");
    let e = import_npy(
        dir.path(),
        "5d.npy",
        &npy_bytes("|u1", false, &[2, 2, 2, 2], &[0; 16]),
        &o,
    )
    .unwrap_err();
    assert!(e.to_string().contains("at most 3"), "{e}");
    let e = import_npy(
        dir.path(),
        "tall.npy",
        &npy_bytes("|u1", false, &[1, 300, 1], &[0; 300]),
        &o,
    )
    .unwrap_err();
    assert!(matches!(e, ImportError::DoesNotFit { .. }), "{e}");
    // u8 storage needs values in [0, 1].
    let ou8 = NpyOptions {
        precision: Precision::U8,
        ..o
    };
    let e = import_npy(
        dir.path(),
        "u.npy",
        &npy_bytes("|u1", false, &[3], &[0, 100, 200]),
        &ou8,
    )
    .unwrap_err();
    assert!(e.to_string().contains("[0, 1]"), "{e}");
    let nan_iso = NpyOptions { iso: f32::NAN, ..o };
    assert!(matches!(
        import_npy(dir.path(), "g.npy", &good, &nan_iso),
        Err(ImportError::Option(_))
    ));
}

/// Undirected edge → number of triangles using it, and directed edge counts.
type EdgeCounts = HashMap<(u32, u32), u32>;

fn edge_use(m: &Mesh) -> (EdgeCounts, EdgeCounts) {
    let mut und = HashMap::new();
    let mut dir = HashMap::new();
    for t in m.indices.chunks_exact(3) {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *und.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            *dir.entry((a, b)).or_insert(0) += 1;
        }
    }
    (und, dir)
}

fn signed_volume_and_area(m: &Mesh) -> (f64, f64) {
    let (mut vol, mut area) = (0.0, 0.0);
    for t in m.indices.chunks_exact(3) {
        let p = |i: u32| m.positions[i as usize].map(|c| c as f64);
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ]
        };
        let bc = cross(b, c);
        vol += (a[0] * bc[0] + a[1] * bc[1] + a[2] * bc[2]) / 6.0;
        let e = cross(
            [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
            [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
        );
        area += 0.5 * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    }
    (vol, area)
}

#[test]
fn sphere_volume_meshes_closed_oriented_and_on_the_surface() {
    let dir = tempfile::tempdir().unwrap();
    // A 40³ sphere of radius 15 in one chunk of 48 (the world is one chunk high).
    let (d, r) = (40usize, 15.0f32);
    let o = NpyOptions {
        iso: 0.0,
        chunk_size: Some(48),
        ..Default::default()
    };
    let w = import_npy(
        dir.path(),
        "s.npy",
        &npy_bytes("<f4", false, &[d, d, d], &f32_le(&sphere(d, r))),
        &o,
    )
    .unwrap();
    let m = mesh::surface_nets(&w, 1.0);
    check_sphere(&m, d, r);
    eprintln!(
        "sphere r {r} in one chunk: {} vertices, {} triangles",
        m.positions.len(),
        m.triangle_count()
    );

    // Wider than high: 90 × 40 × 90 with two spheres → 2×2 chunks of 48, seams in x and z.
    let (wx, wy) = (90usize, 40usize);
    let c = [45.0f32, 19.5, 45.0];
    let mut v = Vec::with_capacity(wx * wy * wx);
    for i in 0..wx {
        for j in 0..wy {
            for k in 0..wx {
                let q = [i as f32 - c[0], j as f32 - c[1], k as f32 - c[2]];
                v.push(r - (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt());
            }
        }
    }
    let w = import_npy(
        dir.path(),
        "wide.npy",
        &npy_bytes("<f4", false, &[wx, wy, wx], &f32_le(&v)),
        &o,
    )
    .unwrap();
    assert_eq!(w.chunk_count(), 4);
    let m = mesh::surface_nets(&w, 1.0);
    let (und, dirs) = edge_use(&m);
    assert!(und.values().all(|&k| k == 2), "closed across chunk seams");
    assert!(
        dirs.values().all(|&k| k == 1),
        "consistently oriented across seams"
    );
    let (vol, _) = signed_volume_and_area(&m);
    let want = 4.0 / 3.0 * std::f64::consts::PI * (r as f64).powi(3);
    assert!((vol - want).abs() < 0.03 * want, "volume {vol} vs {want}");
    eprintln!(
        "sphere across 4 chunks: {} vertices, {} triangles",
        m.positions.len(),
        m.triangle_count()
    );
}

fn check_sphere(m: &Mesh, d: usize, r: f32) {
    let (und, dirs) = edge_use(m);
    assert!(!m.indices.is_empty());
    assert!(
        und.values().all(|&k| k == 2),
        "every edge shared by two triangles: closed"
    );
    assert!(dirs.values().all(|&k| k == 1), "consistently oriented");
    let (vol, area) = signed_volume_and_area(m);
    let r = r as f64;
    let want_v = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let want_a = 4.0 * std::f64::consts::PI * r * r;
    assert!(vol > 0.0, "faces point outwards (positive signed volume)");
    assert!(
        (vol - want_v).abs() < 0.03 * want_v,
        "volume {vol} vs {want_v}"
    );
    assert!(
        (area - want_a).abs() < 0.08 * want_a,
        "area {area} vs {want_a}"
    );
    // Vertices on the sphere; normals outwards. Volume sample i sits at world 1 + i.
    let c = 1.0 + (d as f64 - 1.0) / 2.0;
    for (p, n) in m.positions.iter().zip(&m.normals) {
        let q = [p[0] as f64 - c, p[1] as f64 - c, p[2] as f64 - c];
        let dist = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
        assert!((dist - r).abs() < 0.5, "vertex {p:?} at distance {dist}");
        let dot = (q[0] * n[0] as f64 + q[1] * n[1] as f64 + q[2] * n[2] as f64) / dist;
        assert!(dot > 0.9, "normal {n:?} at {p:?}");
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-5);
    }
}

#[test]
fn flat_heightmap_meshes_to_one_exact_plane() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("flat.png");
    // Height 1 + 9.5 · (255/255) = 10.5: between samples, so only vertical edges cross.
    write_png_l8(&png, 33, 33, |_, _| 255);
    let o = HeightmapOptions {
        height_scale: 9.5,
        chunk_size: Some(16),
        ..Default::default()
    };
    let w = import::heightmap(&png, &o).unwrap();
    assert_eq!(w.chunk_count(), 4);
    let m = mesh::surface_nets(&w, 0.5);
    // 32 × 32 voxels: (32 − 1)² interior vertical edges, two triangles each.
    assert_eq!(m.triangle_count(), 2 * 31 * 31);
    assert_eq!(m.positions.len(), 32 * 32);
    for (p, n) in m.positions.iter().zip(&m.normals) {
        assert!((p[1] - 10.5 * 0.5).abs() < 1e-5, "{p:?}");
        assert_eq!(*n, [0.0, 1.0, 0.0]);
    }
    let (lo, hi) = m.bounds().unwrap();
    assert_eq!((lo[0], lo[2], hi[0], hi[2]), (0.25, 0.25, 15.75, 15.75));
    // Every triangle faces up (counter-clockwise seen from above).
    for t in m.indices.chunks_exact(3) {
        let p = |i: u32| m.positions[i as usize];
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let ny = (b[2] - a[2]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[2] - a[2]);
        assert!(ny > 0.0);
    }
}

#[test]
fn glb_and_obj_files_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let o = NpyOptions {
        iso: 0.0,
        ..Default::default()
    };
    let w = import_npy(
        dir.path(),
        "s.npy",
        &npy_bytes("<f4", false, &[12, 12, 12], &f32_le(&sphere(12, 4.0))),
        &o,
    )
    .unwrap();
    let glb = dir.path().join("s.glb");
    let r = mesh::export(&w, &glb, 1.0).unwrap();
    let m = mesh::surface_nets(&w, 1.0);
    assert_eq!(
        (r.vertices, r.triangles),
        (m.positions.len(), m.triangle_count())
    );
    let b = std::fs::read(&glb).unwrap();
    assert_eq!(r.bytes, b.len() as u64);
    let u32_at = |o: usize| u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]) as usize;
    assert_eq!(&b[..4], b"glTF");
    assert_eq!(u32_at(4), 2);
    assert_eq!(u32_at(8), b.len());
    let jlen = u32_at(12);
    assert_eq!(&b[16..20], b"JSON");
    assert_eq!(jlen % 4, 0);
    let json: serde_json::Value = serde_json::from_slice(&b[20..20 + jlen]).unwrap();
    let blen = u32_at(20 + jlen);
    assert_eq!(&b[24 + jlen..28 + jlen], b"BIN\0");
    let bin = &b[28 + jlen..28 + jlen + blen];
    assert_eq!(json["asset"]["version"], "2.0");
    let acc = &json["accessors"];
    assert_eq!(acc[0]["count"], m.positions.len());
    assert_eq!(acc[2]["count"], m.indices.len());
    assert_eq!(acc[2]["componentType"], 5125);
    let views = &json["bufferViews"];
    let view = |i: usize| {
        let o = views[i]["byteOffset"].as_u64().unwrap() as usize;
        &bin[o..o + views[i]["byteLength"].as_u64().unwrap() as usize]
    };
    let pos: Vec<f32> = view(0)
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(
        pos,
        m.positions.iter().flatten().copied().collect::<Vec<f32>>()
    );
    let idx: Vec<u32> = view(2)
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(idx, m.indices);
    let (lo, _) = m.bounds().unwrap();
    assert_eq!(acc[0]["min"][1].as_f64().unwrap() as f32, lo[1]);

    let obj = dir.path().join("s.obj");
    mesh::export(&w, &obj, 1.0).unwrap();
    let text = std::fs::read_to_string(&obj).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.starts_with("v ")).count(),
        m.positions.len()
    );
    assert_eq!(
        text.lines().filter(|l| l.starts_with("vn ")).count(),
        m.normals.len()
    );
    assert_eq!(
        text.lines().filter(|l| l.starts_with("f ")).count(),
        m.triangle_count()
    );
    let e = mesh::export(&w, &dir.path().join("s.stl"), 1.0).unwrap_err();
    assert!(e.to_string().contains(".glb or .obj"), "{e}");
    // An all-air world has nothing to export.
    let air = import_npy_uniform(
        dir.path(),
        "a.npy",
        &npy_bytes("<f4", false, &[4, 4, 4], &f32_le(&[-1.0; 64])),
        &o,
    );
    assert!(matches!(
        mesh::export(&air, &glb, 1.0),
        Err(mesh::MeshError::Empty(_))
    ));
}

#[test]
fn imported_worlds_round_trip_through_world_files() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("h.png");
    write_png_l16(&png, 20, 20, |x, y| (x * 3000 + y * 170) as u16);
    let o = HeightmapOptions {
        height_scale: 12.0,
        precision: Precision::U16,
        ..Default::default()
    };
    let w = import::heightmap(&png, &o).unwrap();
    let doc = WorldDoc::imported(w, format!("heightmap {}", png.display()));
    let path = dir.path().join("h.isoterra");
    let r = doc.save(&path).unwrap();
    assert_eq!(r.chunks_stored, doc.world().chunk_count());
    let back = WorldDoc::load(&path).unwrap();
    let a: Vec<_> = doc.world().chunks().cloned().collect();
    let b: Vec<_> = back.world().chunks().cloned().collect();
    assert_eq!(a, b);
    assert_eq!(back.origin(), ChunkCoord { x: 0, z: 0 });
}
