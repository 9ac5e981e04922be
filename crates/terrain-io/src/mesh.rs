//! Mesh export of a world's isosurface (surface nets), written as binary glTF (`.glb`) or OBJ, so a
//! world can go on into Blender, Godot or any other tool.
//!
//! Surface nets: every cell (8 samples) whose corners straddle the iso value gets one vertex, the
//! mean of the iso crossings on its 12 edges (linear interpolation, as the ray caster's linear
//! method); every sample edge whose ends straddle the iso value gets one quad joining the vertices of
//! the 4 cells around it, wound so that its front faces the air side (counter-clockwise seen from
//! the air, the glTF and OBJ convention). "Solid" is `density ≥ iso`, as everywhere in isoterra.
//!
//! Contract:
//! - Vertices are shared: one per surface cell of the whole world, across chunk borders (each cell
//!   is owned by the chunk that holds it, each edge by the chunk whose half-open sample range holds
//!   its lower end), so the mesh has no cracks or duplicate seams.
//! - The surface is open where it leaves the world (edges on the world's faces have cells on one side
//!   only); a world with air on every face (an imported volume) gives a closed, consistently
//!   oriented mesh.
//! - Positions are in voxels relative to the world's minimum corner (chunk bounds × chunk size,
//!   y = 0 at the floor), times `scale`; y is up, as in glTF. Normals are the normalised negative
//!   density gradient of the cell (pointing into the air).
//! - Uniform chunks hold no surface and are skipped; chunks are meshed in parallel.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use rayon::prelude::*;

use terrain_core::world::{load_sample, ChunkData, World};

/// An indexed triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    /// Three per triangle.
    pub indices: Vec<u32>,
}

#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("the world has no surface at iso {0}: nothing to export")]
    Empty(f32),
    #[error("cannot export to {path}: unknown mesh format (use .glb or .obj)")]
    Format { path: String },
    #[error("the mesh is too large for a .glb file ({0} bytes; glTF binaries hold at most 4 GiB)")]
    TooLarge(u64),
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

/// What an export wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshReport {
    pub vertices: usize,
    pub triangles: usize,
    pub bytes: u64,
}

impl Mesh {
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Axis-aligned bounds of the positions, `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.positions.iter();
        let first = *it.next()?;
        Some(it.fold((first, first), |(mut lo, mut hi), p| {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
            (lo, hi)
        }))
    }

    /// The binary glTF 2.0 file: one node, one mesh, one triangle primitive with POSITION, NORMAL
    /// and u32 indices.
    pub fn to_glb(&self) -> Result<Vec<u8>, MeshError> {
        let Some((lo, hi)) = self.bounds() else {
            return Err(MeshError::Empty(f32::NAN));
        };
        let vbytes = self.positions.len() * 12;
        let ibytes = self.indices.len() * 4;
        let bin_len = 2 * vbytes + ibytes;
        let json = serde_json::json!({
            "asset": { "version": "2.0", "generator": concat!("isoterra ", env!("CARGO_PKG_VERSION")) },
            "scene": 0,
            "scenes": [{ "nodes": [0] }],
            "nodes": [{ "mesh": 0, "name": "terrain" }],
            "meshes": [{ "name": "terrain", "primitives": [{
                "attributes": { "POSITION": 0, "NORMAL": 1 },
                "indices": 2,
                "mode": 4
            }]}],
            "buffers": [{ "byteLength": bin_len }],
            "bufferViews": [
                { "buffer": 0, "byteOffset": 0, "byteLength": vbytes, "target": 34962 },
                { "buffer": 0, "byteOffset": vbytes, "byteLength": vbytes, "target": 34962 },
                { "buffer": 0, "byteOffset": 2 * vbytes, "byteLength": ibytes, "target": 34963 }
            ],
            "accessors": [
                { "bufferView": 0, "componentType": 5126, "count": self.positions.len(),
                  "type": "VEC3", "min": lo, "max": hi },
                { "bufferView": 1, "componentType": 5126, "count": self.normals.len(),
                  "type": "VEC3" },
                { "bufferView": 2, "componentType": 5125, "count": self.indices.len(),
                  "type": "SCALAR" }
            ]
        });
        let mut j = serde_json::to_vec(&json).expect("JSON values always serialise");
        while j.len() & 3 != 0 {
            j.push(b' ');
        }
        let bin_padded = bin_len.next_multiple_of(4);
        let total = 12 + 8 + j.len() as u64 + 8 + bin_padded as u64;
        if total > u32::MAX as u64 {
            return Err(MeshError::TooLarge(total));
        }
        let mut out = Vec::with_capacity(total as usize);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&(total as u32).to_le_bytes());
        out.extend_from_slice(&(j.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&j);
        out.extend_from_slice(&(bin_padded as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        for v in self.positions.iter().chain(&self.normals) {
            for c in v {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        for i in &self.indices {
            out.extend_from_slice(&i.to_le_bytes());
        }
        out.resize(total as usize, 0);
        Ok(out)
    }

    /// Wavefront OBJ with normals (1-based indices).
    pub fn write_obj(&self, w: &mut impl Write) -> std::io::Result<()> {
        writeln!(
            w,
            "# isoterra surface: {} vertices, {} triangles",
            self.positions.len(),
            self.triangle_count()
        )?;
        writeln!(w, "o terrain")?;
        for p in &self.positions {
            writeln!(w, "v {} {} {}", p[0], p[1], p[2])?;
        }
        for n in &self.normals {
            writeln!(w, "vn {} {} {}", n[0], n[1], n[2])?;
        }
        for t in self.indices.chunks_exact(3) {
            let (a, b, c) = (t[0] + 1, t[1] + 1, t[2] + 1);
            writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
        }
        Ok(())
    }

    /// Writes `.glb` or `.obj` by the path's extension (to a temporary file renamed into place, so
    /// an interrupted export never leaves half a mesh under the name).
    pub fn save(&self, path: &Path) -> Result<MeshReport, MeshError> {
        let p = path.display().to_string();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        let wr = |source| MeshError::Write {
            path: p.clone(),
            source,
        };
        let bytes = match ext.as_deref() {
            Some("glb") => self.to_glb()?,
            Some("obj") => {
                let mut v = Vec::new();
                self.write_obj(&mut v).map_err(wr)?;
                v
            }
            _ => return Err(MeshError::Format { path: p }),
        };
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("mesh");
        let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&bytes)?;
            f.sync_all()?;
            std::fs::rename(&tmp, path)
        };
        if let Err(e) = write() {
            let _ = std::fs::remove_file(&tmp);
            return Err(wr(e));
        }
        Ok(MeshReport {
            vertices: self.positions.len(),
            triangles: self.triangle_count(),
            bytes: bytes.len() as u64,
        })
    }
}

/// Corner `k` of a cell at offset `(k & 1, (k >> 1) & 1, k >> 2)`; the 12 edges as corner pairs.
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// One chunk's share: the vertices of the cells it owns and the quads of the edges it owns.
struct Part {
    /// Global cell, position, normal.
    vertices: Vec<([i32; 3], [f32; 3], [f32; 3])>,
    /// Four global cells, counter-clockwise seen from the air.
    quads: Vec<[[i32; 3]; 4]>,
}

/// The surface-nets mesh of `world` at its iso value (see the module docs), positions × `scale`.
pub fn surface_nets(world: &World, scale: f32) -> Mesh {
    let Some((clo, _)) = world.chunk_bounds() else {
        return Mesh::default();
    };
    let n = world.chunk_size() as i32;
    let s = n as usize + 1;
    let iso = world.desc.iso;
    let p = world.desc.precision;
    let offset = [clo.x * n, 0, clo.z * n];
    let has_cell = |c: [i32; 3]| {
        (0..n).contains(&c[1])
            && world
                .chunk(terrain_core::world::ChunkCoord {
                    x: c[0].div_euclid(n),
                    z: c[2].div_euclid(n),
                })
                .is_some()
    };
    let chunks: Vec<_> = world.chunks().collect();
    let parts: Vec<Part> = chunks
        .par_iter()
        .map(|chunk| {
            let mut part = Part {
                vertices: Vec::new(),
                quads: Vec::new(),
            };
            let ChunkData::Dense { samples, .. } = &chunk.data else {
                return part;
            };
            let at = |x: usize, y: usize, z: usize| load_sample(p, samples, x + s * (y + s * z));
            let o = [chunk.coord.x * n, 0, chunk.coord.z * n];
            let nu = n as usize;
            // Vertices of the owned cells.
            for z in 0..nu {
                for y in 0..nu {
                    for x in 0..nu {
                        let mut c = [0f32; 8];
                        let mut inside = 0;
                        for (k, v) in c.iter_mut().enumerate() {
                            *v = at(x + (k & 1), y + ((k >> 1) & 1), z + (k >> 2));
                            inside += (*v >= iso) as u32;
                        }
                        if inside == 0 || inside == 8 {
                            continue;
                        }
                        let mut sum = [0f64; 3];
                        let mut count = 0;
                        for &(a, b) in &EDGES {
                            if (c[a] >= iso) == (c[b] >= iso) {
                                continue;
                            }
                            let t = ((iso - c[a]) / (c[b] - c[a])).clamp(0.0, 1.0) as f64;
                            for (ax, s) in sum.iter_mut().enumerate() {
                                let pa = ((a >> ax) & 1) as f64;
                                let pb = ((b >> ax) & 1) as f64;
                                *s += pa + (pb - pa) * t;
                            }
                            count += 1;
                        }
                        let cell = [o[0] + x as i32, y as i32, o[2] + z as i32];
                        let pos = [0, 1, 2].map(|ax| {
                            ((cell[ax] - offset[ax]) as f64 + sum[ax] / count as f64) as f32 * scale
                        });
                        // Density gradient from the corners: mean difference along each axis.
                        let mut g = [0f32; 3];
                        for (k, v) in c.iter().enumerate() {
                            for (ax, ga) in g.iter_mut().enumerate() {
                                *ga += if (k >> ax) & 1 == 1 { *v } else { -*v };
                            }
                        }
                        let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                        let normal = if len > 0.0 && len.is_finite() {
                            [-g[0] / len, -g[1] / len, -g[2] / len]
                        } else {
                            [0.0, 1.0, 0.0]
                        };
                        part.vertices.push((cell, pos, normal));
                    }
                }
            }
            // Quads of the owned edges: lower end at local x, z in 0..n, y in 0..=n.
            for z in 0..nu {
                for y in 0..=nu {
                    for x in 0..nu {
                        let v0 = at(x, y, z);
                        let base = [o[0] + x as i32, y as i32, o[2] + z as i32];
                        for axis in 0..3 {
                            let mut e = [x, y, z];
                            e[axis] += 1;
                            if e[1] > nu {
                                continue;
                            }
                            let v1 = at(e[0], e[1], e[2]);
                            let (s0, s1) = (v0 >= iso, v1 >= iso);
                            if s0 == s1 {
                                continue;
                            }
                            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                            let cell = |du: i32, dv: i32| {
                                let mut c = base;
                                c[u] += du;
                                c[v] += dv;
                                c
                            };
                            let mut q = [cell(-1, -1), cell(0, -1), cell(0, 0), cell(-1, 0)];
                            if !q.iter().all(|&c| has_cell(c)) {
                                continue;
                            }
                            // Solid at the lower end: the surface faces +axis.
                            if !s0 {
                                q.reverse();
                            }
                            part.quads.push(q);
                        }
                    }
                }
            }
            part
        })
        .collect();
    let mut mesh = Mesh::default();
    let mut index: HashMap<[i32; 3], u32> = HashMap::new();
    for part in &parts {
        for (cell, pos, normal) in &part.vertices {
            index.insert(*cell, mesh.positions.len() as u32);
            mesh.positions.push(*pos);
            mesh.normals.push(*normal);
        }
    }
    for part in &parts {
        for q in &part.quads {
            let Some(i) = q
                .iter()
                .map(|c| index.get(c).copied())
                .collect::<Option<Vec<u32>>>()
            else {
                continue;
            };
            // Split along the shorter diagonal (better-shaped triangles).
            let d = |a: usize, b: usize| {
                let (pa, pb) = (mesh.positions[i[a] as usize], mesh.positions[i[b] as usize]);
                (0..3).map(|k| (pa[k] - pb[k]).powi(2)).sum::<f32>()
            };
            if d(0, 2) <= d(1, 3) {
                mesh.indices
                    .extend_from_slice(&[i[0], i[1], i[2], i[0], i[2], i[3]]);
            } else {
                mesh.indices
                    .extend_from_slice(&[i[0], i[1], i[3], i[1], i[2], i[3]]);
            }
        }
    }
    mesh
}

/// Meshes `world` and writes it to `path` (`.glb` or `.obj`); an empty surface is an error.
pub fn export(world: &World, path: &Path, scale: f32) -> Result<MeshReport, MeshError> {
    let mesh = surface_nets(world, scale);
    if mesh.indices.is_empty() {
        return Err(MeshError::Empty(world.desc.iso));
    }
    mesh.save(path)
}
