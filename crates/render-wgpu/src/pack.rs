//! Sparse packing on the device, wgpu side (`terrain_core::sparse::PackDevice`): the scratch strip
//! is the backend's own generated world, `pack_table` (`pack.wgsl`) writes the tables and headers
//! into a scratch buffer of which only the headers come back, `pack_bricks` writes the regions into
//! destination pages, and `pack_install` makes the destination the world. The recipe (strips,
//! placement) is `terrain_core::sparse::device_generate_sparse`, shared with the OpenCL backend.
//!
//! Destination pages grow on demand (straight to the size `pack_expect` gives, else by doubling,
//! up to `pack_page_words`) rather than being made at the full page size, so a small world never
//! holds a page-limit-sized buffer; `pack_install` keeps a page within 2 % of its words as it is
//! and cuts the others to the layout's size (a sparse layout has no occupancy words: the regions carry them). Every wgpu error inside a call is caught by
//! an error scope.

use terrain_core::backend::BackendError;
use terrain_core::layout::{
    ChunkRecord, PackParams, OCC_BRICK_WORDS, PACK_BRICKS_GROUP, PACK_GROUP, PACK_HEADER_WORDS,
};
use terrain_core::packed::PackedWorld;
use terrain_core::resident::{split_groups, GenSpec};
use terrain_core::sparse::PackDevice;
use terrain_core::world::WorldDesc;

use crate::backend::{pop_scope, push_error_scopes, WgpuBackend};
use crate::compute::{layout_entry as entry, module_pipelines};

// `pack_table` is `@workgroup_size(PACK_GROUP)` with a scan over `PACK_GROUP` counts in workgroup
// memory; `pack_bricks` is `@workgroup_size(PACK_BRICKS_GROUP)`.
const _: () = assert!(PACK_GROUP == 256 && PACK_BRICKS_GROUP == 64);

/// The packing pipelines (one bind group layout for both entry points).
pub(crate) struct PackKernels {
    layout: wgpu::BindGroupLayout,
    table: wgpu::ComputePipeline,
    bricks: wgpu::ComputePipeline,
    /// Bound where an entry point does not use a binding (`dst` of `pack_table`).
    dummy: wgpu::Buffer,
}

/// A packing in progress: the scratch tables of the last `pack_tables` and the destination.
#[derive(Default)]
pub(crate) struct PackState {
    scratch: Option<wgpu::Buffer>,
    /// `pack_begin` started this packing.
    begun: bool,
    /// Destination pages by index (`None`: not named yet), each as large as written so far.
    pages: Vec<Option<wgpu::Buffer>>,
    /// The expected final words of each destination page (`pack_expect`; 0: none given).
    expected: Vec<usize>,
}

/// Slack (a fraction of the used words) up to which `pack_install` keeps a destination page as the
/// world's page instead of allocating one of the exact size and copying into it.
const KEEP_SLACK: u64 = 50;

impl PackKernels {
    fn new(b: &WgpuBackend) -> Result<PackKernels, BackendError> {
        let read = wgpu::BufferBindingType::Storage { read_only: true };
        let write = wgpu::BufferBindingType::Storage { read_only: false };
        let (layout, [table, bricks]) = module_pipelines(
            b,
            "pack.wgsl",
            &crate::shaders::pack_source(),
            &[
                entry(
                    0,
                    wgpu::BufferBindingType::Uniform,
                    std::mem::size_of::<PackParams>() as u64,
                ),
                entry(1, read, 16),
                entry(2, read, 4),
                entry(3, read, 4),
                entry(4, read, std::mem::size_of::<ChunkRecord>() as u64),
                entry(5, write, 4),
                entry(6, write, 4),
            ],
            ["pack_table", "pack_bricks"],
        )?;
        Ok(PackKernels {
            layout,
            table,
            bricks,
            dummy: b.world_buffer("pack dummy", 16),
        })
    }
}

impl WgpuBackend {
    fn pack_kernels(&mut self) -> Result<(), BackendError> {
        if self.pack_kernels.is_none() {
            self.pack_kernels = Some(PackKernels::new(self)?);
        }
        Ok(())
    }

    /// The parameter and job buffers of one packing dispatch.
    fn pack_inputs(&self, p: &PackParams, jobs: &[[u32; 4]]) -> (wgpu::Buffer, wgpu::Buffer) {
        let params = self.init_buffer(
            "pack params",
            bytemuck::bytes_of(p),
            wgpu::BufferUsages::UNIFORM,
        );
        let jobs = self.init_buffer(
            "pack jobs",
            bytemuck::cast_slice(jobs),
            wgpu::BufferUsages::STORAGE,
        );
        (params, jobs)
    }

    /// A bind group of the packing layout.
    fn pack_bind(&self, buffers: [&wgpu::Buffer; 7]) -> wgpu::BindGroup {
        let k = self.pack_kernels.as_ref().expect("pack kernels made");
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        self.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("pack"),
            layout: &k.layout,
            entries: &entries,
        })
    }

    /// The words the world's buffers hold, read back: records, grid, occupancy and every sample
    /// page (for tests that compare a device-packed world with a host-packed one word for word).
    pub fn read_world_words(&mut self) -> Result<WorldWords, BackendError> {
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let buffers: Vec<&wgpu::Buffer> = [&w.records, &w.grid, &w.occupancy]
            .into_iter()
            .chain(&w.pages)
            .collect();
        let mut words = Vec::with_capacity(buffers.len());
        for b in buffers {
            let readback = self.device().create_buffer(&wgpu::BufferDescriptor {
                label: Some("world readback"),
                size: b.size(),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let mut encoder =
                self.device()
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("world readback"),
                    });
            encoder.copy_buffer_to_buffer(b, 0, &readback, 0, b.size());
            self.queue().submit([encoder.finish()]);
            let bytes = self.map_read(&readback)?;
            self.read_back += bytes.len() as u64;
            words.push(bytemuck::pod_collect_to_vec::<u8, u32>(&bytes));
        }
        let mut it = words.into_iter();
        let records: Vec<u32> = it.next().expect("records");
        Ok(WorldWords {
            records: bytemuck::pod_collect_to_vec(bytemuck::cast_slice::<u32, u8>(&records)),
            grid: it.next().expect("grid"),
            occupancy: it.next().expect("occupancy"),
            pages: it.collect(),
        })
    }
}

/// The world's buffers as words ([`WgpuBackend::read_world_words`]; buffers of no words read as
/// their 4-byte minimum).
#[derive(Clone, Debug, PartialEq)]
pub struct WorldWords {
    pub records: Vec<ChunkRecord>,
    pub grid: Vec<u32>,
    pub occupancy: Vec<u32>,
    pub pages: Vec<Vec<u32>>,
}

/// The device half of `terrain_core::sparse::device_generate_sparse`.
impl PackDevice for WgpuBackend {
    fn pack_page_words(&self) -> usize {
        self.max_page_words()
    }

    fn pack_generate(&mut self, spec: &GenSpec) -> Result<Option<f64>, BackendError> {
        self.generate_resident(spec)
    }

    /// One submission (`pack_table` per job, then the headers copied into a small staging
    /// buffer), one wait; only the headers are read back.
    fn pack_tables(
        &mut self,
        params: &PackParams,
        page: usize,
        jobs: &[[u32; 4]],
    ) -> Result<Vec<u32>, BackendError> {
        self.pack_kernels()?;
        let max = self.limits().max_compute_workgroups_per_dimension as usize;
        let sw = terrain_core::reference::pack::scratch_words(params) as u64;
        let nb3 = params.bricks_per_edge.pow(3) as u64;
        let hw = PACK_HEADER_WORDS as u64;
        let scratch_words = jobs.iter().map(|j| j[3] as u64 + sw).max().unwrap_or(0);
        let scopes = push_error_scopes(self.device());
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let src = w
            .pages
            .get(page)
            .ok_or_else(|| BackendError::Invalid(format!("pack_tables: no scratch page {page}")))?;
        let scratch = self.world_buffer("pack scratch", scratch_words * 4);
        let header_bytes = (jobs.len() as u64 * hw * 4).max(16);
        let staging = self.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("pack headers"),
            size: header_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("pack tables"),
            });
        let k = self.pack_kernels.as_ref().expect("made");
        for part in jobs.chunks(max.max(1)) {
            let mut p = *params;
            p.job_count = part.len() as u32;
            let (ubuf, jbuf) = self.pack_inputs(&p, part);
            let bind = self.pack_bind([
                &ubuf,
                &jbuf,
                src,
                &w.occupancy,
                &w.records,
                &scratch,
                &k.dummy,
            ]);
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("pack_table"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&k.table);
            pass.set_bind_group(0, &bind, &[]);
            pass.dispatch_workgroups(part.len() as u32, 1, 1);
        }
        for (i, j) in jobs.iter().enumerate() {
            encoder.copy_buffer_to_buffer(
                &scratch,
                (j[3] as u64 + nb3) * 4,
                &staging,
                i as u64 * hw * 4,
                hw * 4,
            );
        }
        self.queue().submit([encoder.finish()]);
        scopes.pop("pack_table")?;
        let bytes = self.map_read(&staging)?;
        self.read_back += jobs.len() as u64 * hw * 4;
        self.pack.scratch = Some(scratch);
        let mut headers: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes);
        headers.truncate(jobs.len() * hw as usize);
        Ok(headers)
    }

    fn pack_expect(&mut self, page: usize, words: usize) {
        if self.pack.expected.len() <= page {
            self.pack.expected.resize(page + 1, 0);
        }
        self.pack.expected[page] = words;
    }

    fn pack_begin(&mut self) -> Result<(), BackendError> {
        self.pack = PackState {
            scratch: None,
            begun: true,
            pages: Vec::new(),
            expected: Vec::new(),
        };
        Ok(())
    }

    /// One submission, not waited for: the destination page grown where the jobs reach past it,
    /// `pack_bricks` (workgroups x, y over the brick space, z the job).
    fn pack_copy(
        &mut self,
        params: &PackParams,
        src: usize,
        dst: usize,
        jobs: &[[u32; 4]],
    ) -> Result<(), BackendError> {
        if !self.pack.begun {
            return Err(BackendError::Invalid("pack_copy before pack_begin".into()));
        }
        self.pack_kernels()?;
        let max = self.limits().max_compute_workgroups_per_dimension;
        let page_words = self.pack_page_words() as u64;
        // The most a region can take: table, two constant bricks, every brick stored, each brick
        // a block of its occupancy words and its samples.
        // A page with an expected size (`pack_expect`, never below the end of a region placed in
        // it) is made that large at once; without one, as large as the jobs can reach.
        let expected = self.pack.expected.get(dst).copied().unwrap_or(0) as u64;
        let need = if expected > 0 {
            expected
        } else {
            let nb3 = params.bricks_per_edge.pow(3) as u64;
            let region_max = nb3 + (2 + nb3) * (params.brick_words + OCC_BRICK_WORDS) as u64;
            jobs.iter()
                .map(|j| j[2] as u64 + region_max)
                .max()
                .unwrap_or(0)
        }
        .min(page_words);
        let scopes = push_error_scopes(self.device());
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("pack copy"),
            });
        if self.pack.pages.len() <= dst {
            self.pack.pages.resize_with(dst + 1, || None);
        }
        let have = self.pack.pages[dst].as_ref().map_or(0, |b| b.size() / 4);
        let t = std::time::Instant::now();
        if have < need {
            // Straight to the expected size, else by doubling: the allocation is the host's cost
            // (about 21 ms a GiB on the H200).
            let words = if expected > 0 {
                need
            } else {
                need.max(2 * have).min(page_words)
            };
            let grown = self.world_buffer(&format!("packed page {dst}"), words * 4);
            if let Some(old) = &self.pack.pages[dst] {
                encoder.copy_buffer_to_buffer(old, 0, &grown, 0, old.size());
            }
            self.pack.pages[dst] = Some(grown);
            // Where the copy phase's host time goes (`RUST_LOG=render_wgpu=debug`).
            log::debug!(
                "pack_copy: page {dst} grown {} -> {} MiB in {:.1} ms",
                (have * 4) >> 20,
                (words * 4) >> 20,
                t.elapsed().as_secs_f64() * 1e3
            );
        }
        let k = self.pack_kernels.as_ref().expect("made");
        let w = self.world.as_ref().ok_or(BackendError::NoWorld)?;
        let src_page = w
            .pages
            .get(src)
            .ok_or_else(|| BackendError::Invalid(format!("pack_copy: no scratch page {src}")))?;
        let scratch = self
            .pack
            .scratch
            .as_ref()
            .ok_or_else(|| BackendError::Invalid("pack_copy before pack_tables".into()))?;
        let dst_page = self.pack.pages[dst].as_ref().expect("made above");
        let groups = params.brick_space.div_ceil(PACK_BRICKS_GROUP);
        for part in jobs.chunks(max.max(1) as usize) {
            let mut p = *params;
            p.job_count = part.len() as u32;
            let dims = split_groups(groups, part.len() as u32, max);
            if dims[1] > max {
                return Err(BackendError::Invalid(format!(
                    "pack_bricks: {dims:?} workgroups, more than {max} per dimension"
                )));
            }
            let (ubuf, jbuf) = self.pack_inputs(&p, part);
            let bind = self.pack_bind([
                &ubuf,
                &jbuf,
                src_page,
                &w.occupancy,
                &w.records,
                scratch,
                dst_page,
            ]);
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("pack_bricks"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&k.bricks);
            pass.set_bind_group(0, &bind, &[]);
            if dims.iter().all(|&d| d > 0) {
                pass.dispatch_workgroups(dims[0], dims[1], dims[2]);
            }
        }
        let t = std::time::Instant::now();
        self.queue().submit([encoder.finish()]);
        let submitted = t.elapsed().as_secs_f64() * 1e3;
        let t = std::time::Instant::now();
        let popped = scopes.pop("pack_bricks");
        log::debug!(
            "pack_copy: {} jobs to page {dst}: submit {submitted:.1} ms, error scopes {:.1} ms",
            jobs.len(),
            t.elapsed().as_secs_f64() * 1e3
        );
        popped
    }

    /// The layout's buffers (records and grid written): a destination page within 2 % of its
    /// words kept as it is, the other pages allocated at their exact sizes with the destination's
    /// used words copied in; the scratch world and the rest of the destination dropped.
    fn pack_install(&mut self, desc: WorldDesc, packed: PackedWorld) -> Result<(), BackendError> {
        let mut state = std::mem::take(&mut self.pack);
        if !state.begun {
            return Err(BackendError::Invalid(
                "pack_install before pack_begin".into(),
            ));
        }
        if packed.occupancy_words != 0 {
            return Err(BackendError::Invalid(format!(
                "pack_install: {} occupancy words (a sparse layout's bits are in its regions)",
                packed.occupancy_words
            )));
        }
        let page_words = packed.page_words.clone();
        for (p, &words) in page_words.iter().enumerate() {
            let have = state
                .pages
                .get(p)
                .and_then(Option::as_ref)
                .map_or(0, |b| b.size() / 4);
            if words > 0 && (words as u64) > have {
                return Err(BackendError::Invalid(format!(
                    "pack_install: page {p} has {words} words, the destination {have}"
                )));
            }
        }
        // A destination page at most 1/KEEP_SLACK larger than its words becomes the world's page
        // as it is; the others are copied into buffers of their exact sizes.
        let kept: Vec<Option<wgpu::Buffer>> = page_words
            .iter()
            .enumerate()
            .map(|(p, &words)| {
                let b = state.pages.get_mut(p)?;
                let size = b.as_ref()?.size() / 4;
                let w = words as u64;
                (w > 0 && size <= w + w / KEEP_SLACK)
                    .then(|| b.take())
                    .flatten()
            })
            .collect();
        // The scratch world goes first (allocate_world drops it), then the exact buffers.
        let records = packed.records.clone();
        let t = std::time::Instant::now();
        let kept_count = kept.iter().flatten().count();
        let bytes = self.allocate_world_from(desc, packed, &records, false, kept)?;
        log::debug!(
            "pack_install: {kept_count} of {} pages kept, the other buffers ({} MiB of pages in all) allocated in {:.1} ms",
            page_words.len(),
            (page_words.iter().sum::<usize>() * 4) >> 20,
            t.elapsed().as_secs_f64() * 1e3
        );
        let t = std::time::Instant::now();
        let scope = self
            .device()
            .push_error_scope(wgpu::ErrorFilter::Validation);
        let w = self.world.as_ref().expect("allocated");
        let mut encoder = self
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("pack install"),
            });
        for (p, &words) in page_words.iter().enumerate() {
            // A kept page was taken out of `state.pages`: nothing to copy.
            if let (Some(Some(from)), true) = (state.pages.get(p), words > 0) {
                encoder.copy_buffer_to_buffer(from, 0, &w.pages[p], 0, words as u64 * 4);
            }
        }
        self.queue().submit([encoder.finish()]);
        let submitted = t.elapsed().as_secs_f64() * 1e3;
        let t = std::time::Instant::now();
        pop_scope(scope, "pack install")?;
        log::debug!(
            "pack_install: the copies encoded and submitted in {submitted:.1} ms, error scope {:.1} ms",
            t.elapsed().as_secs_f64() * 1e3
        );
        self.last_pack = None;
        self.stats.full_uploads += 1;
        self.stats.last_bytes = bytes;
        // The destination buffers are dropped here; wgpu keeps them until the copies are done.
        Ok(())
    }
}
