//! Kernels handed to a Vulkan driver as SPIR-V that asks for IEEE float behaviour.
//!
//! Vulkan lets a driver flush subnormal `f32` values to zero unless the module declares the
//! `DenormPreserve` execution mode (SPV_KHR_float_controls, core in Vulkan 1.2), and NVIDIA's driver
//! does flush them: every subnormal product of the probe in `tests/rounding.rs` came back as zero on
//! the H100, while the CPU reference, OpenCL and lavapipe keep them. WGSL cannot say "preserve
//! denormals" and wgpu's WGSL path never declares the mode, so where the device offers it
//! (`shaderDenormPreserveFloat32`, and `SignedZeroInfNanPreserve` next to it) [`ShaderFactory`] compiles the composed WGSL with naga itself,
//! with the options wgpu's Vulkan backend uses, adds the capability and the execution mode to the
//! words ([`add_float_controls`]) and creates the module through wgpu's SPIR-V passthrough
//! (`Features::PASSTHROUGH_SHADERS`). Every kernel module of the backend goes through
//! [`ShaderFactory::module`], so one decision covers render, query, generation, brush, occupancy
//! and edit kernels. The passthrough is taken wherever the driver offers either control, so
//! lavapipe (which offers `SignedZeroInfNanPreserve` and keeps subnormals without being asked)
//! runs the same path in the tests.
//!
//! `ISOTERRA_SPIRV=0` keeps wgpu's own WGSL path; `ISOTERRA_SPIRV=1` asks for the passthrough even
//! where the driver reports no float control (the module then declares none);
//! `ISOTERRA_SPIRV=denorm` declares `DenormPreserve` alone (to measure what
//! `SignedZeroInfNanPreserve` costs); `nobound` (alone or after a comma) leaves out naga's loop
//! bounding, which wgpu always asks for, to measure its cost (the kernels' loops are bounded by
//! their own counters); `noinline` marks the traversal `DontInline` ([`NOINLINE_FUNCTIONS`]), to
//! measure one copy of it against one per call site.

use std::borrow::Cow;

/// The float behaviour a module declares (and the driver reports it can honour).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FloatControls {
    /// `DenormPreserve 32`: subnormal `f32` operands and results are kept, not flushed to zero.
    pub denorm_preserve: bool,
    /// `SignedZeroInfNanPreserve 32`: no optimisation may assume away −0, ±∞ or NaN (the
    /// traversal's `1/d` of an axis-parallel ray is ±∞ by design).
    pub signed_zero_inf_nan_preserve: bool,
}

impl FloatControls {
    /// `denorm+szinp`, `denorm`, `szinp` or `none`, for logs and bench rows.
    pub fn label(self) -> &'static str {
        match (self.denorm_preserve, self.signed_zero_inf_nan_preserve) {
            (true, true) => "denorm+szinp",
            (true, false) => "denorm",
            (false, true) => "szinp",
            (false, false) => "none",
        }
    }
}

/// What the Vulkan physical device behind an adapter reports.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct VulkanCaps {
    /// `VkPhysicalDeviceProperties::apiVersion`.
    api_version: u32,
    /// The float controls the device can honour for 32-bit floats.
    controls: FloatControls,
    /// `robustBufferAccess2` is offered (wgpu enables it, and then leaves buffer bounds to the
    /// driver).
    robust_buffer_access2: bool,
}

impl VulkanCaps {
    /// The float controls the device can honour for 32-bit floats.
    pub(crate) fn controls(&self) -> FloatControls {
        self.controls
    }
}

/// Asks the Vulkan driver behind `adapter` what it offers; `None` for another API.
pub(crate) fn vulkan_caps(adapter: &wgpu::Adapter) -> Option<VulkanCaps> {
    // SAFETY: the hal adapter is only read, while `adapter` is alive; the two queries are plain
    // property and feature reads of its physical device.
    unsafe {
        let hal = adapter.as_hal::<wgpu::hal::api::Vulkan>()?;
        let instance = hal.shared_instance().raw_instance();
        let physical = hal.raw_physical_device();
        let api_version = instance
            .get_physical_device_properties(physical)
            .api_version;
        if api_version < ash::vk::API_VERSION_1_1 {
            return Some(VulkanCaps {
                api_version,
                ..VulkanCaps::default()
            });
        }
        let mut float = ash::vk::PhysicalDeviceFloatControlsProperties::default();
        let mut props = ash::vk::PhysicalDeviceProperties2::default().push_next(&mut float);
        instance.get_physical_device_properties2(physical, &mut props);
        let has_robustness2 = instance
            .enumerate_device_extension_properties(physical)
            .unwrap_or_default()
            .iter()
            .any(|e| e.extension_name_as_c_str() == Ok(ash::ext::robustness2::NAME));
        let mut robustness2 = ash::vk::PhysicalDeviceRobustness2FeaturesEXT::default();
        if has_robustness2 {
            let mut features =
                ash::vk::PhysicalDeviceFeatures2::default().push_next(&mut robustness2);
            instance.get_physical_device_features2(physical, &mut features);
        }
        Some(VulkanCaps {
            api_version,
            controls: FloatControls {
                denorm_preserve: float.shader_denorm_preserve_float32 == ash::vk::TRUE,
                signed_zero_inf_nan_preserve: float.shader_signed_zero_inf_nan_preserve_float32
                    == ash::vk::TRUE,
            },
            robust_buffer_access2: has_robustness2
                && robustness2.robust_buffer_access2 == ash::vk::TRUE,
        })
    }
}

/// The SPIR-V target of a device whose modules go through the passthrough.
#[derive(Clone, Debug)]
struct SpirvTarget {
    /// The SPIR-V version wgpu's Vulkan backend would write for this device.
    lang_version: (u8, u8),
    /// Buffer accesses unchecked by naga (the driver's `robustBufferAccess2` bounds them), as wgpu
    /// does on such a device; `Restrict` otherwise.
    robust_buffers: bool,
    controls: FloatControls,
    /// naga's `force_loop_bounding` (wgpu always sets it); off only to measure what it costs, the
    /// kernels' loops being bounded by their own counters.
    loop_bounding: bool,
    /// Functions marked `DontInline` ([`mark_dont_inline`]): `ISOTERRA_SPIRV=noinline` asks the
    /// driver to keep [`NOINLINE_FUNCTIONS`] as calls, to measure whether one called copy of the
    /// traversal instead of one inlined per call site (first-hit, any-hit) relieves register
    /// pressure.
    dont_inline: bool,
}

/// The functions `ISOTERRA_SPIRV=noinline` marks `DontInline`: the traversal, called from the
/// first-hit and the any-hit call sites (and inlined at each by default).
pub const NOINLINE_FUNCTIONS: &[&str] = &["trace_world"];

/// How the backend turns composed WGSL into a shader module: wgpu's own WGSL path, or naga's
/// SPIR-V with float controls through the passthrough.
#[derive(Clone, Debug, Default)]
pub struct ShaderFactory {
    target: Option<SpirvTarget>,
    /// The last composed text naga parsed and validated, with its module: the pipelines of one
    /// module's entry points are made one after another (occupancy, edit, generation), and each
    /// would otherwise parse the same text again.
    parsed: std::sync::Arc<std::sync::Mutex<Option<Parsed>>>,
}

type Parsed = (
    String,
    std::sync::Arc<(naga::Module, naga::valid::ModuleInfo)>,
);

impl ShaderFactory {
    /// wgpu's WGSL path (any device, no float controls).
    pub fn wgsl() -> ShaderFactory {
        ShaderFactory::default()
    }

    /// The factory for a device opened on an adapter with `caps`; `env` is `ISOTERRA_SPIRV`.
    /// Returns it with the features the device must be created with.
    pub(crate) fn decide(
        adapter_features: wgpu::Features,
        caps: Option<VulkanCaps>,
        env: Option<&str>,
    ) -> (ShaderFactory, wgpu::Features) {
        let Some(caps) = caps else {
            return (ShaderFactory::wgsl(), wgpu::Features::empty());
        };
        let can = adapter_features.contains(wgpu::Features::PASSTHROUGH_SHADERS)
            && caps.api_version >= ash::vk::API_VERSION_1_1;
        let tokens: Vec<&str> = env
            .map(|e| e.split(',').map(str::trim).collect())
            .unwrap_or_default();
        let has = |t: &str| tokens.contains(&t);
        let wanted = if has("0") {
            false
        } else if has("1") || has("denorm") || has("nobound") || has("noinline") {
            true
        } else {
            // Wherever the driver offers a float control: on lavapipe (`SignedZeroInfNanPreserve`
            // only) the tests then run the path NVIDIA's driver gets.
            caps.controls != FloatControls::default()
        };
        let mut controls = caps.controls;
        if has("denorm") {
            controls.signed_zero_inf_nan_preserve = false;
        }
        if !(can && wanted) {
            return (ShaderFactory::wgsl(), wgpu::Features::empty());
        }
        let lang_version = match caps.api_version {
            v if v >= ash::vk::API_VERSION_1_3 => (1, 6),
            v if v >= ash::vk::API_VERSION_1_2 => (1, 5),
            _ => (1, 3),
        };
        let target = SpirvTarget {
            lang_version,
            robust_buffers: caps.robust_buffer_access2,
            controls,
            loop_bounding: !has("nobound"),
            dont_inline: has("noinline"),
        };
        (
            ShaderFactory {
                target: Some(target),
                parsed: Default::default(),
            },
            wgpu::Features::PASSTHROUGH_SHADERS,
        )
    }

    /// The float controls the modules declare; `None` on wgpu's WGSL path.
    pub fn float_controls(&self) -> Option<FloatControls> {
        self.target.as_ref().map(|t| t.controls)
    }

    /// A line for logs: `spirv 1.6 denorm+szinp` or `wgsl`.
    pub fn describe(&self) -> String {
        match &self.target {
            Some(t) => format!(
                "spirv {}.{} {}{}{}",
                t.lang_version.0,
                t.lang_version.1,
                t.controls.label(),
                if t.loop_bounding { "" } else { " nobound" },
                if t.dont_inline { " noinline" } else { "" }
            ),
            None => "wgsl".into(),
        }
    }

    /// The compute pipeline of entry point `entry` of the composed WGSL `text` on `layout`, whose
    /// one bind group layout has the entries `bindings` ([`ShaderFactory::module`]).
    pub fn compute_pipeline(
        &self,
        device: &wgpu::Device,
        label: &str,
        text: &str,
        layout: &wgpu::PipelineLayout,
        bindings: &[u32],
        entry: &str,
    ) -> Result<wgpu::ComputePipeline, String> {
        let make = |module: &wgpu::ShaderModule| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: Some(layout),
                module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        if self.target.is_none() {
            return Ok(make(&self.module(device, label, text, entry, bindings)?));
        }
        // A driver that refuses the passthrough module (or the pipeline made from it) gets wgpu's
        // own path for this kernel, with a warning, rather than no kernel.
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = make(&self.module(device, label, text, entry, bindings)?);
        match pollster::block_on(scope.pop()) {
            None => Ok(pipeline),
            Some(e) => {
                eprintln!(
                    "wgpu: the driver refused `{label}` as SPIR-V with float controls ({}); \
                     using wgpu's WGSL path for it: {e}",
                    self.describe()
                );
                Ok(make(
                    &ShaderFactory::wgsl().module(device, label, text, entry, bindings)?,
                ))
            }
        }
    }

    /// The module of entry point `entry` of the composed WGSL `text` on `device` (which must have
    /// been created with the features [`ShaderFactory::decide`] returned), for a pipeline whose one
    /// bind group layout has the entries `bindings` (group 0). A WGSL or naga error is `Err` with
    /// the log; errors of the device itself surface in the caller's error scope, as on wgpu's path.
    ///
    /// As wgpu's Vulkan backend does, the SPIR-V is written per pipeline: for `entry` alone, with
    /// the layout's bindings renumbered densely in ascending order (wgpu-hal numbers a descriptor
    /// set layout's bindings 0, 1, 2, … and hands naga that map).
    pub fn module(
        &self,
        device: &wgpu::Device,
        label: &str,
        text: &str,
        entry: &str,
        bindings: &[u32],
    ) -> Result<wgpu::ShaderModule, String> {
        let Some(target) = &self.target else {
            return Ok(device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(text.into()),
            }));
        };
        let parsed = {
            let mut last = self.parsed.lock().unwrap_or_else(|e| e.into_inner());
            match &*last {
                Some((t, m)) if t == text => m.clone(),
                _ => {
                    let m = std::sync::Arc::new(crate::compute::validate_wgsl_info(label, text)?);
                    *last = Some((text.to_string(), m.clone()));
                    m
                }
            }
        };
        let (module, info) = (&parsed.0, &parsed.1);
        let words = target.compile(label, module, info, entry, bindings)?;
        let entry_points: Vec<wgpu::PassthroughShaderEntryPoint<'_>> = module
            .entry_points
            .iter()
            .filter(|e| e.name == entry)
            .map(|e| wgpu::PassthroughShaderEntryPoint {
                name: Cow::Owned(e.name.clone()),
                workgroup_size: (
                    e.workgroup_size[0],
                    e.workgroup_size[1],
                    e.workgroup_size[2],
                ),
            })
            .collect();
        // SAFETY: the words are naga's own output for a module that passed naga's validation, with
        // the options wgpu's Vulkan backend uses, plus the capability and execution modes the
        // driver reported it supports (`decide`); every pipeline made from it has an explicit
        // layout matching the WGSL bindings (group = descriptor set, binding = binding, as wgpu
        // maps them).
        Ok(unsafe {
            device.create_shader_module_passthrough(wgpu::ShaderModuleDescriptorPassthrough {
                label: Some(label),
                entry_points: Cow::Owned(entry_points),
                spirv: Some(Cow::Owned(words)),
                ..Default::default()
            })
        })
    }
}

impl SpirvTarget {
    /// The SPIR-V of entry point `entry` of naga's validated `module` for a layout of `bindings`,
    /// with the float controls added.
    fn compile(
        &self,
        label: &str,
        module: &naga::Module,
        info: &naga::valid::ModuleInfo,
        entry: &str,
        bindings: &[u32],
    ) -> Result<Vec<u32>, String> {
        let stage = module
            .entry_points
            .iter()
            .find(|e| e.name == entry)
            .ok_or_else(|| format!("{label} has no entry point `{entry}`"))?
            .stage;
        let pipeline = naga::back::spv::PipelineOptions {
            shader_stage: stage,
            entry_point: entry.to_string(),
        };
        let words =
            naga::back::spv::write_vec(module, info, &self.options(bindings), Some(&pipeline))
                .map_err(|e| format!("{label}: naga's SPIR-V writer: {e}"))?;
        let words = add_float_controls(&words, self.controls)?;
        if self.dont_inline {
            mark_dont_inline(&words, NOINLINE_FUNCTIONS)
        } else {
            Ok(words)
        }
    }

    /// The writer options of wgpu-hal's Vulkan device (wgpu 30) for a compute pipeline whose
    /// layout has `bindings` in group 0.
    fn options(&self, bindings: &[u32]) -> naga::back::spv::Options<'static> {
        use naga::back::spv;
        use naga::proc::{BoundsCheckPolicies, BoundsCheckPolicy};
        let mut sorted = bindings.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        let binding_map = sorted
            .iter()
            .enumerate()
            .map(|(i, &b)| {
                (
                    naga::ResourceBinding {
                        group: 0,
                        binding: b,
                    },
                    spv::BindingInfo {
                        descriptor_set: 0,
                        binding: i as u32,
                        binding_array_size: None,
                    },
                )
            })
            .collect();
        spv::Options {
            binding_map,
            fake_missing_bindings: false,
            lang_version: self.lang_version,
            // `DEBUG` (names) only where `mark_dont_inline` needs the functions' names.
            flags: spv::WriterFlags::LABEL_VARYINGS
                | spv::WriterFlags::FORCE_POINT_SIZE
                | if self.dont_inline {
                    spv::WriterFlags::DEBUG
                } else {
                    spv::WriterFlags::empty()
                },
            bounds_check_policies: BoundsCheckPolicies {
                index: BoundsCheckPolicy::Restrict,
                buffer: if self.robust_buffers {
                    BoundsCheckPolicy::Unchecked
                } else {
                    BoundsCheckPolicy::Restrict
                },
                image_load: BoundsCheckPolicy::Restrict,
                binding_array: BoundsCheckPolicy::Unchecked,
            },
            zero_initialize_workgroup_memory: spv::ZeroInitializeWorkgroupMemoryMode::Polyfill,
            force_loop_bounding: self.loop_bounding,
            emit_int_div_checks: true,
            ..spv::Options::default()
        }
    }
}

const OP_NAME: u32 = 5;
const OP_FUNCTION: u32 = 54;
const FUNCTION_CONTROL_DONT_INLINE: u32 = 0x2;
const OP_EXTENSION: u32 = 10;
const OP_CAPABILITY: u32 = 17;
const OP_ENTRY_POINT: u32 = 15;
const OP_EXECUTION_MODE: u32 = 16;
const OP_EXECUTION_MODE_ID: u32 = 331;
const CAPABILITY_DENORM_PRESERVE: u32 = 4464;
const CAPABILITY_SIGNED_ZERO_INF_NAN_PRESERVE: u32 = 4466;
const MODE_DENORM_PRESERVE: u32 = 4459;
const MODE_SIGNED_ZERO_INF_NAN_PRESERVE: u32 = 4461;
const SPIRV_MAGIC: u32 = 0x0723_0203;

/// The instructions of a SPIR-V module after its five-word header, as (opcode, words) slices;
/// `Err` for a malformed stream.
pub fn instructions(words: &[u32]) -> Result<Vec<(u32, &[u32])>, String> {
    if words.len() < 5 || words[0] != SPIRV_MAGIC {
        return Err("not a SPIR-V module (magic number)".into());
    }
    let mut out = Vec::new();
    let mut at = 5;
    while at < words.len() {
        let count = (words[at] >> 16) as usize;
        if count == 0 || at + count > words.len() {
            return Err(format!(
                "instruction at word {at} has a bad word count {count}"
            ));
        }
        out.push((words[at] & 0xffff, &words[at..at + count]));
        at += count;
    }
    Ok(out)
}

/// `s` as a SPIR-V literal string: UTF-8, NUL-terminated, padded to whole little-endian words.
fn literal_string(s: &str) -> Vec<u32> {
    let mut bytes = s.as_bytes().to_vec();
    bytes.push(0);
    while !bytes.len().is_multiple_of(4) {
        bytes.push(0);
    }
    bytes
        .chunks(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn instruction(opcode: u32, operands: &[u32]) -> Vec<u32> {
    let mut v = vec![((operands.len() as u32 + 1) << 16) | opcode];
    v.extend_from_slice(operands);
    v
}

/// `words` with `DontInline` set in the function control of every function named in `names`
/// (`OpName`, which naga writes with `WriterFlags::DEBUG`); a function the module does not use is
/// simply absent. `Err` for a malformed stream.
pub fn mark_dont_inline(words: &[u32], names: &[&str]) -> Result<Vec<u32>, String> {
    let list = instructions(words)?;
    let wanted: Vec<Vec<u32>> = names.iter().map(|n| literal_string(n)).collect();
    let ids: Vec<u32> = list
        .iter()
        .filter(|(op, w)| *op == OP_NAME && w.len() >= 3 && wanted.iter().any(|n| w[2..] == n[..]))
        .map(|(_, w)| w[1])
        .collect();
    let mut out = words[..5].to_vec();
    for (op, w) in &list {
        let at = out.len();
        out.extend_from_slice(w);
        if *op == OP_FUNCTION && w.len() == 5 && ids.contains(&w[2]) {
            out[at + 3] |= FUNCTION_CONTROL_DONT_INLINE;
        }
    }
    Ok(out)
}

/// `words` with the capabilities, the extension (SPIR-V before 1.4) and one execution mode per
/// entry point that `controls` asks for, each in its section of the module's logical layout.
pub fn add_float_controls(words: &[u32], controls: FloatControls) -> Result<Vec<u32>, String> {
    let list = instructions(words)?;
    let mut caps = Vec::new();
    let mut modes = Vec::new();
    if controls.denorm_preserve {
        caps.push(CAPABILITY_DENORM_PRESERVE);
        modes.push(MODE_DENORM_PRESERVE);
    }
    if controls.signed_zero_inf_nan_preserve {
        caps.push(CAPABILITY_SIGNED_ZERO_INF_NAN_PRESERVE);
        modes.push(MODE_SIGNED_ZERO_INF_NAN_PRESERVE);
    }
    if caps.is_empty() {
        return Ok(words.to_vec());
    }
    let version = words[1];
    let needs_extension = version < 0x0001_0400;
    let entry_functions: Vec<u32> = list
        .iter()
        .filter(|(op, _)| *op == OP_ENTRY_POINT)
        .map(|(_, w)| w[2])
        .collect();
    if entry_functions.is_empty() {
        return Err("the module has no entry point".into());
    }
    let mut out = words[..5].to_vec();
    let (mut caps_done, mut modes_done, mut seen_entry) = (false, false, false);
    for (op, w) in &list {
        if !caps_done && *op != OP_CAPABILITY {
            for &c in &caps {
                out.extend(instruction(OP_CAPABILITY, &[c]));
            }
            if needs_extension {
                out.extend(instruction(
                    OP_EXTENSION,
                    &literal_string("SPV_KHR_float_controls"),
                ));
            }
            caps_done = true;
        }
        seen_entry |= *op == OP_ENTRY_POINT;
        if seen_entry
            && !modes_done
            && !matches!(
                *op,
                OP_ENTRY_POINT | OP_EXECUTION_MODE | OP_EXECUTION_MODE_ID
            )
        {
            for &f in &entry_functions {
                for &m in &modes {
                    out.extend(instruction(OP_EXECUTION_MODE, &[f, m, 32]));
                }
            }
            modes_done = true;
        }
        out.extend_from_slice(w);
    }
    if !modes_done {
        return Err("the module ends inside its entry-point section".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    impl SpirvTarget {
        /// `compile` from the text: naga's module and the words.
        fn compile_text(
            &self,
            label: &str,
            text: &str,
            entry: &str,
            bindings: &[u32],
        ) -> Result<(naga::Module, Vec<u32>), String> {
            let (module, info) = crate::compute::validate_wgsl_info(label, text)?;
            let words = self.compile(label, &module, &info, entry, bindings)?;
            Ok((module, words))
        }
    }

    const KERNEL: &str = "@group(0) @binding(0) var<storage, read_write> v: array<f32>;\n\
        @compute @workgroup_size(8, 1, 1) fn first(@builtin(global_invocation_id) i: vec3<u32>) \
        { v[i.x] = v[i.x] * 0.5; }\n\
        @compute @workgroup_size(4, 2, 1) fn second(@builtin(global_invocation_id) i: vec3<u32>) \
        { v[i.x] = v[i.x] + 1.0; }\n";

    const ENTRY: &str = "first";

    fn target(version: (u8, u8), controls: FloatControls) -> SpirvTarget {
        SpirvTarget {
            lang_version: version,
            robust_buffers: true,
            controls,
            loop_bounding: true,
            dont_inline: false,
        }
    }

    const BOTH: FloatControls = FloatControls {
        denorm_preserve: true,
        signed_zero_inf_nan_preserve: true,
    };

    #[test]
    fn every_entry_point_declares_the_modes_once() {
        for version in [(1, 3), (1, 5), (1, 6)] {
            let plain = target(version, FloatControls::default())
                .compile_text("k", KERNEL, ENTRY, &[0])
                .unwrap()
                .1;
            let words = target(version, BOTH)
                .compile_text("k", KERNEL, ENTRY, &[0])
                .unwrap()
                .1;
            let list = instructions(&words).unwrap();
            let count = |op: u32, f: &dyn Fn(&[u32]) -> bool| {
                list.iter().filter(|(o, w)| *o == op && f(w)).count()
            };
            assert_eq!(
                count(OP_CAPABILITY, &|w| w[1] == CAPABILITY_DENORM_PRESERVE),
                1
            );
            assert_eq!(
                count(OP_CAPABILITY, &|w| w[1]
                    == CAPABILITY_SIGNED_ZERO_INF_NAN_PRESERVE),
                1
            );
            let ext = literal_string("SPV_KHR_float_controls");
            let extensions = count(OP_EXTENSION, &|w| w[1..] == ext[..]);
            assert_eq!(extensions, usize::from(version < (1, 4)), "{version:?}");
            let entries: Vec<u32> = list
                .iter()
                .filter(|(o, _)| *o == OP_ENTRY_POINT)
                .map(|(_, w)| w[2])
                .collect();
            assert_eq!(
                entries.len(),
                1,
                "written for one entry point, as wgpu-hal does"
            );
            for f in entries {
                for m in [MODE_DENORM_PRESERVE, MODE_SIGNED_ZERO_INF_NAN_PRESERVE] {
                    let n = count(OP_EXECUTION_MODE, &|w| w[1..] == [f, m, 32]);
                    assert_eq!(n, 1, "entry {f} mode {m}");
                }
                // The workgroup size stays declared next to the new modes.
                assert_eq!(count(OP_EXECUTION_MODE, &|w| w[1] == f && w[2] == 17), 1);
            }
            // Logical layout: every capability before every other instruction, every execution
            // mode after every entry point and before the first instruction of a later section.
            let ops: Vec<u32> = list.iter().map(|(o, _)| *o).collect();
            let last_cap = ops.iter().rposition(|&o| o == OP_CAPABILITY).unwrap();
            assert!(ops[..last_cap].iter().all(|&o| o == OP_CAPABILITY));
            let first_mode = ops.iter().position(|&o| o == OP_EXECUTION_MODE).unwrap();
            let last_mode = ops.iter().rposition(|&o| o == OP_EXECUTION_MODE).unwrap();
            let last_entry = ops.iter().rposition(|&o| o == OP_ENTRY_POINT).unwrap();
            assert!(last_entry < first_mode);
            assert!(ops[first_mode..=last_mode]
                .iter()
                .all(|&o| o == OP_EXECUTION_MODE));
            // Nothing else changed: removing what was added gives naga's words back.
            let added = 2 * 2 + 2 * 4 + if version < (1, 4) { ext.len() + 1 } else { 0 };
            assert_eq!(words.len(), plain.len() + added);
            assert_eq!(words[..5], plain[..5]);
        }
    }

    #[test]
    fn bindings_are_numbered_as_wgpu_hal_numbers_its_layouts() {
        const SPARSE: &str = "@group(0) @binding(7) var<storage, read_write> a: array<f32>;\n\
            @group(0) @binding(3) var<storage, read> b: array<f32>;\n\
            @group(0) @binding(5) var<storage, read_write> unused_here: array<f32>;\n\
            @compute @workgroup_size(8) fn k(@builtin(global_invocation_id) i: vec3<u32>) \
            { a[i.x] = b[i.x]; }\n\
            @compute @workgroup_size(8) fn other(@builtin(global_invocation_id) i: vec3<u32>) \
            { unused_here[i.x] = 1.0; }\n";
        const OP_DECORATE: u32 = 71;
        const DECORATION_BINDING: u32 = 33;
        // The layout of `k`'s pipeline: bindings 3 and 7 (5 belongs to another pipeline).
        let (_, words) = target((1, 6), BOTH)
            .compile_text("sparse", SPARSE, "k", &[7, 3])
            .unwrap();
        let mut numbers: Vec<u32> = instructions(&words)
            .unwrap()
            .iter()
            .filter(|(o, w)| *o == OP_DECORATE && w[2] == DECORATION_BINDING)
            .map(|(_, w)| w[3])
            .collect();
        numbers.sort_unstable();
        assert_eq!(numbers, [0, 1]);
        // A binding the layout lacks is an error, not a silent guess.
        assert!(target((1, 6), BOTH)
            .compile_text("sparse", SPARSE, "k", &[7])
            .is_err());
        assert!(target((1, 6), BOTH)
            .compile_text("sparse", SPARSE, "missing", &[7, 3])
            .is_err());
    }

    #[test]
    fn no_controls_leaves_the_words_alone() {
        let plain = target((1, 6), FloatControls::default())
            .compile_text("k", KERNEL, ENTRY, &[0])
            .unwrap()
            .1;
        let again = add_float_controls(&plain, FloatControls::default()).unwrap();
        assert_eq!(plain, again);
    }

    #[test]
    fn noinline_marks_the_named_function_alone() {
        const CALLS: &str = "@group(0) @binding(0) var<storage, read_write> v: array<f32>;\n\
            fn trace_world(x: f32) -> f32 { return x * 0.5; }\n\
            fn other(x: f32) -> f32 { return x + 1.0; }\n\
            @compute @workgroup_size(8) fn k(@builtin(global_invocation_id) i: vec3<u32>) \
            { v[i.x] = trace_world(v[i.x]) + trace_world(other(v[i.x + 1u])); }\n";
        let mut t = target((1, 6), FloatControls::default());
        t.dont_inline = true;
        let words = t.compile_text("k", CALLS, "k", &[0]).unwrap().1;
        let list = instructions(&words).unwrap();
        let name_of = |id: u32| {
            list.iter()
                .find(|(op, w)| *op == OP_NAME && w[1] == id)
                .map(|(_, w)| w[2..].to_vec())
        };
        let functions: Vec<(Option<Vec<u32>>, u32)> = list
            .iter()
            .filter(|(op, _)| *op == OP_FUNCTION)
            .map(|(_, w)| (name_of(w[2]), w[3]))
            .collect();
        assert_eq!(functions.len(), 3, "{functions:?}");
        for (name, control) in &functions {
            let marked = name.as_deref() == Some(&literal_string("trace_world")[..]);
            assert_eq!(
                control & FUNCTION_CONTROL_DONT_INLINE != 0,
                marked,
                "{name:?}"
            );
        }
        // Without the token nothing is marked, and marking is idempotent.
        let plain = target((1, 6), FloatControls::default())
            .compile_text("k", CALLS, "k", &[0])
            .unwrap()
            .1;
        assert!(instructions(&plain)
            .unwrap()
            .iter()
            .all(|(op, w)| *op != OP_FUNCTION || w[3] & FUNCTION_CONTROL_DONT_INLINE == 0));
        assert_eq!(mark_dont_inline(&words, NOINLINE_FUNCTIONS).unwrap(), words);
    }

    #[test]
    fn malformed_words_are_an_error() {
        assert!(instructions(&[1, 2, 3]).is_err());
        let plain = target((1, 6), FloatControls::default())
            .compile_text("k", KERNEL, ENTRY, &[0])
            .unwrap()
            .1;
        // Cut inside the first instruction longer than one word.
        let mut at = 5;
        while plain[at] >> 16 == 1 {
            at += 1;
        }
        let mut cut = plain.clone();
        cut.truncate(at + 1);
        assert!(add_float_controls(&cut, BOTH).is_err());
        let mut zero = plain;
        zero[5] &= 0xffff;
        assert!(add_float_controls(&zero, BOTH).is_err());
    }

    #[test]
    fn the_env_decides_only_where_the_device_can() {
        let caps = VulkanCaps {
            api_version: ash::vk::API_VERSION_1_3,
            controls: BOTH,
            robust_buffer_access2: true,
        };
        let all = wgpu::Features::PASSTHROUGH_SHADERS;
        let (f, needs) = ShaderFactory::decide(all, Some(caps), None);
        assert_eq!(f.float_controls(), Some(BOTH));
        assert_eq!(needs, all);
        assert_eq!(f.describe(), "spirv 1.6 denorm+szinp");
        let (f, needs) = ShaderFactory::decide(all, Some(caps), Some("0"));
        assert_eq!((f.float_controls(), needs), (None, wgpu::Features::empty()));
        let (f, _) = ShaderFactory::decide(wgpu::Features::empty(), Some(caps), Some("1"));
        assert_eq!(f.float_controls(), None);
        let (f, _) = ShaderFactory::decide(all, None, Some("1"));
        assert_eq!(f.float_controls(), None);
        let none = VulkanCaps {
            controls: FloatControls::default(),
            ..caps
        };
        let (f, _) = ShaderFactory::decide(all, Some(none), None);
        assert_eq!(f.float_controls(), None);
        let (f, _) = ShaderFactory::decide(all, Some(none), Some("1"));
        assert_eq!(f.float_controls(), Some(FloatControls::default()));
        let szinp = VulkanCaps {
            controls: FloatControls {
                denorm_preserve: false,
                signed_zero_inf_nan_preserve: true,
            },
            ..caps
        };
        let (f, _) = ShaderFactory::decide(all, Some(szinp), None);
        assert_eq!(f.describe(), "spirv 1.6 szinp");
        let (f, _) = ShaderFactory::decide(all, Some(caps), Some("denorm"));
        assert_eq!(f.describe(), "spirv 1.6 denorm");
        let (f, _) = ShaderFactory::decide(all, Some(caps), Some("denorm,nobound"));
        assert_eq!(f.describe(), "spirv 1.6 denorm nobound");
        let (f, _) = ShaderFactory::decide(all, Some(caps), Some("noinline"));
        assert!(f.describe().ends_with(" noinline"), "{}", f.describe());
    }
}
