//! Presentation: the window surface, and a full-screen pass ([`Blit`]) that shows a backend's colour
//! output (RGBA8 words, nearest-neighbour scaled to the target).
//!
//! Design: the window is presented by the wgpu backend's own device ([`Presenter::new`] picks the
//! adapter that can present to the window and opens the backend on it), so a wgpu frame never leaves
//! the GPU: the blit binds the backend's display buffer directly and is recorded into the same
//! command encoder as the display kernel. OpenCL and CPU frames arrive as host RGBA8 words (4 bytes a
//! pixel) and are uploaded into a buffer of the blit's own. The benchmark drives the same [`Blit`]
//! into an offscreen texture of the window's format.
//!
//! Progressive refinement: while the camera and the world rest, the viewer renders frames whose
//! sample sequences advance (`FrameUniform::frame_index`: AO and soft-shadow directions, sub-pixel
//! positions) and the blit averages them ([`Blit::set_accumulation`]): a compute pass keeps a
//! running mean per pixel in f32 on the device and the full-screen pass shows its RGBA8 image. Any
//! change restarts the mean with weight 1.

use std::sync::Arc;

use anyhow::{anyhow, bail, Context, Result};
use winit::window::Window;

const BLIT_WGSL: &str = r#"
// Shows the renderer's RGBA8 output on the window, nearest-neighbour scaled.
struct Blit { src_w: u32, src_h: u32, dst_w: u32, dst_h: u32, srgb_target: u32, _p0: u32, _p1: u32, _p2: u32 }
@group(0) @binding(0) var<storage, read> colors: array<u32>;
@group(0) @binding(1) var<uniform> blit: Blit;

@vertex
fn vs(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = f32((i << 1u) & 2u);
    let y = f32(i & 2u);
    return vec4<f32>(x * 2.0 - 1.0, 1.0 - y * 2.0, 0.0, 1.0);
}

@fragment
fn fs(@builtin(position) pos: vec4<f32>) -> @location(0) vec4<f32> {
    let x = min(u32(pos.x * f32(blit.src_w) / f32(blit.dst_w)), blit.src_w - 1u);
    let y = min(u32(pos.y * f32(blit.src_h) / f32(blit.dst_h)), blit.src_h - 1u);
    let c = unpack4x8unorm(colors[y * blit.src_w + x]);
    if (blit.srgb_target != 0u) {
        // The renderer's colours are display-referred; an sRGB target would encode them again.
        return vec4<f32>(pow(c.rgb, vec3<f32>(2.2)), 1.0);
    }
    return vec4<f32>(c.rgb, 1.0);
}
"#;

/// The blit as a compute pass writing the target as a storage texture (`FORMAT` replaced by its
/// WGSL name): the same pixels as `BLIT_WGSL`'s fragment shader (its `pos` is the pixel centre),
/// without the raster pipeline. On the H100, whose graphics units sit in few of its TPCs, the
/// full-screen fragment pass took 0.31 ms at 1920×1080 and 1.28 ms at 3840×2160 (2026-12-25).
const BLIT_CS_WGSL: &str = r#"
struct Blit { src_w: u32, src_h: u32, dst_w: u32, dst_h: u32, srgb_target: u32, _p0: u32, _p1: u32, _p2: u32 }
@group(0) @binding(0) var<storage, read> colors: array<u32>;
@group(0) @binding(1) var<uniform> blit: Blit;
@group(1) @binding(0) var target_image: texture_storage_2d<FORMAT, write>;

@compute @workgroup_size(8, 8, 1)
fn cs(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= blit.dst_w || g.y >= blit.dst_h) {
        return;
    }
    let px = f32(g.x) + 0.5;
    let py = f32(g.y) + 0.5;
    let x = min(u32(px * f32(blit.src_w) / f32(blit.dst_w)), blit.src_w - 1u);
    let y = min(u32(py * f32(blit.src_h) / f32(blit.dst_h)), blit.src_h - 1u);
    let c = unpack4x8unorm(colors[y * blit.src_w + x]);
    textureStore(target_image, vec2<i32>(g.xy), vec4<f32>(c.rgb, 1.0));
}
"#;

/// Whether the blit can write a target of `format` from a compute pass on `device` (a non-sRGB
/// 8-bit RGBA format a storage texture may have); the target must then carry
/// `TextureUsages::STORAGE_BINDING` ([`Blit::with_storage_target`]).
pub fn storage_blit_format(device: &wgpu::Device, format: wgpu::TextureFormat) -> bool {
    match format {
        wgpu::TextureFormat::Rgba8Unorm => true,
        wgpu::TextureFormat::Bgra8Unorm => device
            .features()
            .contains(wgpu::Features::BGRA8UNORM_STORAGE),
        _ => false,
    }
}

/// Running mean of the frames of a progressive sequence: frame `n` (0-based) enters with weight
/// `1 / (n + 1)`, so frame 0 replaces whatever was there.
const ACCUM_WGSL: &str = r#"
struct Accum { w: u32, h: u32, n: u32, _p: u32 }
@group(0) @binding(0) var<storage, read> src: array<u32>;
@group(0) @binding(1) var<storage, read_write> acc: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> dst: array<u32>;
@group(0) @binding(3) var<uniform> p: Accum;

@compute @workgroup_size(8, 8, 1)
fn accumulate(@builtin(global_invocation_id) g: vec3<u32>) {
    if (g.x >= p.w || g.y >= p.h) {
        return;
    }
    let i = g.y * p.w + g.x;
    let c = unpack4x8unorm(src[i]);
    var a = c;
    if (p.n > 0u) {
        a = acc[i] + (c - acc[i]) / f32(p.n + 1u);
    }
    acc[i] = a;
    dst[i] = pack4x8unorm(a);
}
"#;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct AccumParams {
    w: u32,
    h: u32,
    n: u32,
    _pad: u32,
}

/// A bind group layout entry for a buffer at `binding`, seen by `stage`.
fn buffer_entry(
    binding: u32,
    stage: wgpu::ShaderStages,
    ty: wgpu::BufferBindingType,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: stage,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// The accumulation pass and its device buffers (the running mean, the image shown).
struct Accumulator {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    params: wgpu::Buffer,
    /// Mean (16 bytes a pixel), shown image (4 bytes a pixel), and their capacity in pixels.
    buffers: Option<(wgpu::Buffer, wgpu::Buffer, u64)>,
    /// The pass's bind group and the source buffer it reads.
    bind: Option<(wgpu::BindGroup, wgpu::Buffer)>,
}

impl Accumulator {
    fn new(device: &wgpu::Device) -> Accumulator {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("accumulate"),
            source: wgpu::ShaderSource::Wgsl(ACCUM_WGSL.into()),
        });
        let entry = |binding, ty| buffer_entry(binding, wgpu::ShaderStages::COMPUTE, ty);
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("accumulate"),
            entries: &[
                entry(0, wgpu::BufferBindingType::Storage { read_only: true }),
                entry(1, wgpu::BufferBindingType::Storage { read_only: false }),
                entry(2, wgpu::BufferBindingType::Storage { read_only: false }),
                entry(3, wgpu::BufferBindingType::Uniform),
            ],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("accumulate"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("accumulate"),
            layout: Some(&pl),
            module: &module,
            entry_point: Some("accumulate"),
            compilation_options: Default::default(),
            cache: None,
        });
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("accumulate params"),
            size: std::mem::size_of::<AccumParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Accumulator {
            pipeline,
            layout,
            params,
            buffers: None,
            bind: None,
        }
    }

    /// Records the pass folding `src` (`w × h` RGBA8 words) into the mean as frame `n`; returns
    /// the buffer of the image to show.
    fn encode(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        src: &wgpu::Buffer,
        (w, h): (u32, u32),
        n: u32,
    ) -> wgpu::Buffer {
        let pixels = w as u64 * h as u64;
        if self
            .buffers
            .as_ref()
            .is_none_or(|(_, _, cap)| *cap < pixels)
        {
            let buf = |label, bytes: u64| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: bytes.max(16),
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: false,
                })
            };
            self.buffers = Some((
                buf("accumulated mean", pixels * 16),
                buf("accumulated", pixels * 4),
                pixels,
            ));
            self.bind = None;
        }
        let (acc, dst, _) = self.buffers.as_ref().expect("made above");
        if self.bind.as_ref().is_none_or(|(_, b)| b != src) {
            let entries = [
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: src.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: acc.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: dst.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: self.params.as_entire_binding(),
                },
            ];
            let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("accumulate"),
                layout: &self.layout,
                entries: &entries,
            });
            self.bind = Some((group, src.clone()));
        }
        let p = AccumParams { w, h, n, _pad: 0 };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("accumulate"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind.as_ref().expect("made above").0, &[]);
        pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
        dst.clone()
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct BlitParams {
    src_w: u32,
    src_h: u32,
    dst_w: u32,
    dst_h: u32,
    srgb_target: u32,
    _pad: [u32; 3],
}

/// The full-screen pass that shows RGBA8 words: a device buffer bound directly (wgpu frames) or
/// host colours uploaded into a buffer of its own (OpenCL and CPU frames).
pub struct Blit {
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    params: wgpu::Buffer,
    /// The buffer host colours are uploaded into, and its capacity in bytes.
    host: Option<(wgpu::Buffer, u64)>,
    /// The bind group and the buffer it binds.
    bind: Option<(wgpu::BindGroup, wgpu::Buffer)>,
    src: (u32, u32),
    /// Bytes uploaded by the last `upload`.
    pub last_upload_bytes: u64,
    device: wgpu::Device,
    /// The progressive mean, and the index of the frame shown in its sequence (`None`: the frame
    /// is shown as it is).
    accum: Accumulator,
    accumulate: Option<u32>,
    /// The blit's bind group for the accumulated image, and that buffer.
    accum_bind: Option<(wgpu::BindGroup, wgpu::Buffer)>,
    /// The compute blit and the layout of its target's bind group, where the target is a storage
    /// texture ([`Blit::with_storage_target`]).
    compute: Option<(wgpu::ComputePipeline, wgpu::BindGroupLayout)>,
}

impl Blit {
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> Blit {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("blit"),
            source: wgpu::ShaderSource::Wgsl(BLIT_WGSL.into()),
        });
        let entry = |binding, ty| {
            buffer_entry(
                binding,
                wgpu::ShaderStages::FRAGMENT | wgpu::ShaderStages::COMPUTE,
                ty,
            )
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("blit"),
            entries: &[
                entry(0, wgpu::BufferBindingType::Storage { read_only: true }),
                entry(1, wgpu::BufferBindingType::Uniform),
            ],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("blit"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("blit"),
            layout: Some(&pl),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(format.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        let params = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("blit params"),
            size: std::mem::size_of::<BlitParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Blit {
            pipeline,
            layout,
            params,
            host: None,
            bind: None,
            src: (1, 1),
            last_upload_bytes: 0,
            device: device.clone(),
            accum: Accumulator::new(device),
            accumulate: None,
            accum_bind: None,
            compute: None,
        }
    }

    /// A blit onto targets of `format` that carry `TextureUsages::STORAGE_BINDING`: a compute pass
    /// writes them where [`storage_blit_format`] allows it (else the full-screen pass, as [`Blit::new`]).
    pub fn with_storage_target(device: &wgpu::Device, format: wgpu::TextureFormat) -> Blit {
        let mut b = Blit::new(device, format);
        if !storage_blit_format(device, format) {
            return b;
        }
        let name = if format == wgpu::TextureFormat::Rgba8Unorm {
            "rgba8unorm"
        } else {
            "bgra8unorm"
        };
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("blit (compute)"),
            source: wgpu::ShaderSource::Wgsl(BLIT_CS_WGSL.replace("FORMAT", name).into()),
        });
        let target = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("blit target"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::StorageTexture {
                    access: wgpu::StorageTextureAccess::WriteOnly,
                    format,
                    view_dimension: wgpu::TextureViewDimension::D2,
                },
                count: None,
            }],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("blit (compute)"),
            bind_group_layouts: &[Some(&b.layout), Some(&target)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("blit (compute)"),
            layout: Some(&pl),
            module: &module,
            entry_point: Some("cs"),
            compilation_options: Default::default(),
            cache: None,
        });
        b.compute = Some((pipeline, target));
        b
    }

    /// Whether this blit writes its target from a compute pass.
    pub fn is_compute(&self) -> bool {
        self.compute.is_some()
    }

    /// The next shown frame is frame `n` of a progressive sequence (0: the first, which replaces
    /// the mean), or shown as it is (`None`).
    pub fn set_accumulation(&mut self, n: Option<u32>) {
        self.accumulate = n;
    }

    fn group_for(&self, device: &wgpu::Device, buffer: &wgpu::Buffer) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("blit"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: buffer.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: self.params.as_entire_binding(),
                },
            ],
        })
    }

    fn bind_buffer(&mut self, device: &wgpu::Device, buffer: &wgpu::Buffer) {
        if self.bind.as_ref().is_some_and(|(_, b)| b == buffer) {
            return;
        }
        let group = self.group_for(device, buffer);
        self.bind = Some((group, buffer.clone()));
    }

    /// Shows `buffer`, whose first `w × h` words are the frame's colours (the wgpu backend's display
    /// buffer: bound in place, nothing copied).
    pub fn show_device_buffer(
        &mut self,
        device: &wgpu::Device,
        buffer: &wgpu::Buffer,
        w: u32,
        h: u32,
    ) {
        self.bind_buffer(device, buffer);
        self.src = (w.max(1), h.max(1));
        self.last_upload_bytes = 0;
    }

    /// Uploads and shows host RGBA8 words (`w × h`).
    pub fn upload(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        colors: &[u32],
        w: u32,
        h: u32,
    ) {
        let bytes = (colors.len() * 4).max(4) as u64;
        if self.host.as_ref().is_none_or(|(_, cap)| *cap < bytes) {
            let buf = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("frame colours"),
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            self.host = Some((buf, bytes));
        }
        let buf = self.host.as_ref().expect("made above").0.clone();
        queue.write_buffer(&buf, 0, bytemuck::cast_slice(colors));
        self.bind_buffer(device, &buf);
        self.src = (w.max(1), h.max(1));
        self.last_upload_bytes = colors.len() as u64 * 4;
    }

    /// Records the blit into `encoder`, drawing onto `view` (`dst_w × dst_h`, `srgb`: an sRGB target).
    pub fn encode(
        &mut self,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        view: &wgpu::TextureView,
        dst: (u32, u32),
        srgb: bool,
    ) {
        self.encode_timed(queue, encoder, view, dst, srgb, None);
    }

    /// [`Blit::encode`] with timestamps 0 and 1 of `timestamps` written at the start and end of
    /// the blit's pass (the bench's measure of what presentation costs on the device).
    pub fn encode_timed(
        &mut self,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        view: &wgpu::TextureView,
        dst: (u32, u32),
        srgb: bool,
        timestamps: Option<&wgpu::QuerySet>,
    ) {
        let mut shown = self.bind.as_ref().map(|(g, _)| g.clone());
        if let (Some(n), Some((_, src))) = (self.accumulate, self.bind.as_ref()) {
            let src = src.clone();
            let device = self.device.clone();
            let image = self
                .accum
                .encode(&device, queue, encoder, &src, self.src, n);
            if self.accum_bind.as_ref().is_none_or(|(_, b)| *b != image) {
                let g = self.group_for(&device, &image);
                self.accum_bind = Some((g, image));
            }
            shown = self.accum_bind.as_ref().map(|(g, _)| g.clone());
        }
        let p = BlitParams {
            src_w: self.src.0,
            src_h: self.src.1,
            dst_w: dst.0.max(1),
            dst_h: dst.1.max(1),
            srgb_target: srgb as u32,
            _pad: [0; 3],
        };
        queue.write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
        // Nothing to show yet: the render pass below clears the target.
        if let (Some((pipeline, target)), false, Some(bind)) = (&self.compute, srgb, &shown) {
            let image = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("blit target"),
                layout: target,
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(view),
                }],
            });
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("blit (compute)"),
                timestamp_writes: timestamps.map(|query_set| wgpu::ComputePassTimestampWrites {
                    query_set,
                    beginning_of_pass_write_index: Some(0),
                    end_of_pass_write_index: Some(1),
                }),
            });
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, bind, &[]);
            pass.set_bind_group(1, &image, &[]);
            pass.dispatch_workgroups(p.dst_w.div_ceil(8), p.dst_h.div_ceil(8), 1);
            return;
        }
        let timestamp_writes = timestamps.map(|query_set| wgpu::RenderPassTimestampWrites {
            query_set,
            beginning_of_pass_write_index: Some(0),
            end_of_pass_write_index: Some(1),
        });
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("blit"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        if let Some(bind) = &shown {
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, bind, &[]);
            pass.draw(0..3, 0..1);
        }
    }
}

use render_wgpu::backend::type_rank;

pub struct Presenter {
    pub window: Arc<Window>,
    pub surface: wgpu::Surface<'static>,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub config: wgpu::SurfaceConfiguration,
    pub adapter_name: String,
    pub blit: Blit,
}

impl std::fmt::Debug for Presenter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Presenter")
            .field("adapter", &self.adapter_name)
            .finish()
    }
}

impl Presenter {
    /// Opens the window surface, picks an adapter that can present to it (`adapter`: a name
    /// substring, as `--device` gives it), and opens the wgpu backend on that adapter: the
    /// presenter draws with the backend's device.
    pub fn new(
        window: Arc<Window>,
        adapter: Option<&str>,
    ) -> Result<(Presenter, render_wgpu::WgpuBackend)> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let surface = instance
            .create_surface(window.clone())
            .context("creating the window surface")?;
        let all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let wanted = adapter.map(str::to_lowercase);
        let seen: Vec<String> = all.iter().map(|a| a.get_info().name).collect();
        let chosen = all
            .into_iter()
            .filter(|a| a.is_surface_supported(&surface))
            .filter(|a| {
                wanted
                    .as_ref()
                    .is_none_or(|w| a.get_info().name.to_lowercase().contains(w))
            })
            .min_by_key(|a| {
                let i = a.get_info();
                (type_rank(i.device_type), i.backend == wgpu::Backend::Gl)
            });
        let adapter = match chosen {
            Some(a) => a,
            None if wanted.is_some() => bail!(
                "no adapter matching `{}` can present to this window; adapters: {}",
                adapter.unwrap_or_default(),
                seen.join(", ")
            ),
            None => {
                return Err(anyhow!(
                    "no adapter can present to this window (adapters: {})",
                    seen.join(", ")
                ))
            }
        };
        let info = adapter.get_info();
        let adapter_name = format!("{} ({:?})", info.name, info.backend);
        log::info!(
            "viewer: presenting with {adapter_name}, driver {} {}",
            info.driver,
            info.driver_info
        );
        let backend =
            render_wgpu::WgpuBackend::from_adapter(&adapter, &render_wgpu::WgpuOptions::default())
                .context("starting the wgpu backend on the window's adapter")?;
        crate::backends::hold_clocks_for(&info.name);
        let device = backend.device().clone();
        let queue = backend.queue().clone();
        let size = window.inner_size();
        let caps = surface.get_capabilities(&adapter);
        let format = caps
            .formats
            .iter()
            .copied()
            .find(|f| !f.is_srgb())
            .or(caps.formats.first().copied())
            .context("the surface offers no format")?;
        // The blit writes the window from a compute pass where the surface allows storage.
        let storage = caps.usages.contains(wgpu::TextureUsages::STORAGE_BINDING)
            && storage_blit_format(&device, format);
        let config = wgpu::SurfaceConfiguration {
            usage: if storage {
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::STORAGE_BINDING
            } else {
                wgpu::TextureUsages::RENDER_ATTACHMENT
            },
            format,
            color_space: Default::default(),
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: wgpu::PresentMode::AutoVsync,
            desired_maximum_frame_latency: 2,
            alpha_mode: caps.alpha_modes[0],
            view_formats: vec![],
        };
        surface.configure(&device, &config);
        let blit = if storage {
            Blit::with_storage_target(&device, format)
        } else {
            Blit::new(&device, format)
        };
        log::info!(
            "viewer: surface {format:?}, blit as a {} pass",
            if blit.is_compute() {
                "compute"
            } else {
                "full-screen render"
            }
        );
        Ok((
            Presenter {
                window,
                surface,
                device,
                queue,
                config,
                adapter_name,
                blit,
            },
            backend,
        ))
    }

    /// Reconfigures after a resize; a 0×0 (minimised) window is skipped until it has a size again.
    pub fn resize(&mut self, w: u32, h: u32) {
        if w == 0 || h == 0 {
            return;
        }
        self.config.width = w;
        self.config.height = h;
        self.surface.configure(&self.device, &self.config);
    }

    pub fn is_minimised(&self) -> bool {
        let s = self.window.inner_size();
        s.width == 0 || s.height == 0
    }

    /// Draws the frame: `encoder` already holds the display kernel when the frame is a wgpu one;
    /// the blit and then `overlay` (egui) are recorded after it, and everything is submitted once.
    /// Returns whether a frame was presented (a lost surface skips one).
    pub fn draw(
        &mut self,
        mut encoder: wgpu::CommandEncoder,
        overlay: impl FnOnce(&wgpu::Device, &wgpu::Queue, &mut wgpu::CommandEncoder, &wgpu::TextureView),
    ) -> bool {
        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f)
            | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                // Lost or outdated surface: reconfigure and skip this frame (the display kernel in
                // `encoder` still runs, so picking sees this frame).
                self.surface.configure(&self.device, &self.config);
                self.queue.submit([encoder.finish()]);
                return false;
            }
            _ => {
                self.queue.submit([encoder.finish()]);
                return false;
            }
        };
        let view = frame
            .texture
            .create_view(&wgpu::TextureViewDescriptor::default());
        self.blit.encode(
            &self.queue,
            &mut encoder,
            &view,
            (self.config.width, self.config.height),
            self.config.format.is_srgb(),
        );
        overlay(&self.device, &self.queue, &mut encoder, &view);
        self.queue.submit([encoder.finish()]);
        self.window.pre_present_notify();
        self.queue.present(frame);
        true
    }
}
