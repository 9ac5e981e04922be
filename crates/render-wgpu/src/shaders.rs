//! The WGSL kernel sources, the generated shared header, composition of a kernel variant and its
//! validation by naga (no GPU needed).
//!
//! The sources are embedded at build time from `shaders/wgsl/` (the stems of the kernel registry,
//! `terrain_core::kernels`) and concatenated in the fixed order of [`KERNEL_FILES`] (WGSL declarations are order-independent, so no `#include` is needed). The shared
//! header `shaders/wgsl/shared.wgsl` is `terrain_core::layout::wgsl_header()` verbatim
//! ([`generated_header`]); a test fails when the committed file drifts. A shared field whose Rust
//! name is a WGSL reserved word carries its WGSL name in `layout.rs` (`#[wgsl = "precision_"]` on
//! `FrameUniform::precision`), so nothing here rewrites the header; a test checks that no name the
//! header spells is reserved.

use std::path::{Path, PathBuf};

use terrain_core::packed::WorldVariant;
use terrain_core::query::QueryKinds;
use terrain_core::KernelConfig;

use crate::preprocess::{preprocess, Composed, PreprocessError};

/// The generated header, as committed.
pub const SHARED_WGSL: &str = include_str!("../../../shaders/wgsl/shared.wgsl");
/// The render kernel's generated page bindings and `page_word`, as committed.
pub const PAGES_WGSL: &str = include_str!("../../../shaders/wgsl/pages.wgsl");

/// The generated header, then every render stage of `terrain_core::kernels` (its
/// `for_render_stages!` list, in its order), embedded.
macro_rules! wgsl_stages {
    ($($stem:ident),*) => {
        [
            ("shared.wgsl", SHARED_WGSL),
            ("pages.wgsl", PAGES_WGSL),
            $((
                concat!(stringify!($stem), ".wgsl"),
                include_str!(concat!("../../../shaders/wgsl/", stringify!($stem), ".wgsl")),
            )),*
        ]
    };
}

/// Kernel files in concatenation order, with their embedded text: the generated header, the
/// generated page bindings and the render stages of the kernel registry
/// (`terrain_core::kernels::RENDER_STAGES`).
pub const KERNEL_FILES: [(&str, &str); 2 + terrain_core::kernels::RENDER_STAGES.len()] =
    terrain_core::for_render_stages!(wgsl_stages);

/// `shaders/wgsl/occupancy.wgsl` (composed after the generated header: see [`occupancy_source`]).
pub const OCCUPANCY_WGSL: &str = include_str!("../../../shaders/wgsl/occupancy.wgsl");

/// `shaders/wgsl/decode.wgsl`: the sample decoding of the occupancy and packing modules (a header
/// without bindings, composed before them).
pub const DECODE_WGSL: &str = include_str!("../../../shaders/wgsl/decode.wgsl");

/// The occupancy module: the generated header, `decode.wgsl`, then `occupancy.wgsl` (no
/// preprocessing).
pub fn occupancy_source() -> String {
    format!("{SHARED_WGSL}\n{DECODE_WGSL}\n{OCCUPANCY_WGSL}")
}

/// `shaders/wgsl/pack.wgsl`: device-side sparse packing (composed after the generated header: see
/// [`pack_source`]; CPU twin `terrain_core::reference::pack`).
pub const PACK_WGSL: &str = include_str!("../../../shaders/wgsl/pack.wgsl");

/// The packing module: the generated header, `decode.wgsl`, then `pack.wgsl` (no preprocessing).
pub fn pack_source() -> String {
    format!("{SHARED_WGSL}\n{DECODE_WGSL}\n{PACK_WGSL}")
}

/// The compute entry point of the traversal kernel.
pub const ENTRY_POINT: &str = "render";
/// Workgroup size of `render` (x and y).
pub const WORKGROUP_SIZE: u32 = 8;

/// Binding numbers of group 0 (they must match `render.wgsl`).
pub const BINDING_FRAME: u32 = 0;
pub const BINDING_RECORDS: u32 = 1;
pub const BINDING_GRID: u32 = 2;
pub const BINDING_OCCUPANCY: u32 = 3;
/// First of `MAX_SAMPLE_PAGES` consecutive page bindings.
pub const BINDING_PAGE0: u32 = 4;
pub const BINDING_PIXELS: u32 = BINDING_PAGE0 + terrain_core::packed::MAX_SAMPLE_PAGES as u32;

/// `shaders/wgsl/query.wgsl`: the batched-query kernel, composed after [`KERNEL_FILES`] (whose
/// bindings 0–15 and functions it uses) by [`query_source_paged`].
pub const QUERY_WGSL: &str = include_str!("../../../shaders/wgsl/query.wgsl");
/// The entry point of the query kernel and its own bindings (they must match `query.wgsl`).
pub const QUERY_ENTRY_POINT: &str = "query";
pub const BINDING_QUERIES: u32 = BINDING_PIXELS + 1;
pub const BINDING_QUERY_RESULTS: u32 = BINDING_PIXELS + 2;
pub const BINDING_QUERY_PARAMS: u32 = BINDING_PIXELS + 3;

/// Path of the generated header below the repository root.
pub const SHARED_WGSL_PATH: &str = "shaders/wgsl/shared.wgsl";
/// Path of the generated page bindings below the repository root.
pub const PAGES_WGSL_PATH: &str = "shaders/wgsl/pages.wgsl";

/// A kernel that failed to compose or validate.
#[derive(Debug, thiserror::Error)]
pub enum ShaderError {
    #[error("kernel `{kernel}`: {source}")]
    Preprocess {
        kernel: String,
        #[source]
        source: PreprocessError,
    },
    /// naga rejected the composed WGSL; `log` holds naga's message with original file:line locations.
    #[error("kernel `{kernel}` failed {stage}:\n{log}")]
    Naga {
        kernel: String,
        stage: &'static str,
        log: String,
    },
}

impl ShaderError {
    pub fn kernel(&self) -> &str {
        match self {
            ShaderError::Preprocess { kernel, .. } | ShaderError::Naga { kernel, .. } => kernel,
        }
    }
}

/// The content of `shaders/wgsl/shared.wgsl`: `terrain_core::layout::wgsl_header()`.
pub fn generated_header() -> String {
    terrain_core::layout::wgsl_header()
}

/// Writes [`generated_header`] to `root/shaders/wgsl/shared.wgsl` and [`generated_pages`] to
/// `root/shaders/wgsl/pages.wgsl` (the app's `gen-headers`), returning the header's path. The crate embeds the file at build time, so rebuild afterwards.
pub fn write_generated_header(root: &Path) -> std::io::Result<PathBuf> {
    let path = root.join(SHARED_WGSL_PATH);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&path, generated_header())?;
    std::fs::write(root.join(PAGES_WGSL_PATH), generated_pages())?;
    Ok(path)
}

/// The content of `shaders/wgsl/pages.wgsl`: the `MAX_SAMPLE_PAGES` page bindings from
/// [`BINDING_PAGE0`] on and `page_word` (`terrain_core::layout::wgsl_pages`).
pub fn generated_pages() -> String {
    terrain_core::layout::wgsl_pages(BINDING_PAGE0)
}

/// Composes the embedded kernel for `config`.
pub fn compose(config: &KernelConfig) -> Result<Composed, ShaderError> {
    compose_sources(&KERNEL_FILES, config)
}

/// Composes arbitrary sources (for tests and tools) with `config`'s defines.
pub fn compose_sources(
    sources: &[(&str, &str)],
    config: &KernelConfig,
) -> Result<Composed, ShaderError> {
    preprocess(sources, &config.defines()).map_err(|source| ShaderError::Preprocess {
        kernel: config.label(),
        source,
    })
}

/// Rewrites naga's `wgsl:LINE:COL` locations into the original `file:line`.
fn locate(composed: &Composed, emitted: &str, line: Option<u32>) -> String {
    let mut log = String::new();
    if let Some((file, l)) = line.and_then(|l| composed.origin(l as usize)) {
        log.push_str(&format!("at {file}:{l}\n"));
    }
    for text in emitted.lines() {
        // codespan prints `┌─ wgsl:LINE:COL` headers and `LINE │ source` rows; append the origin.
        let header = text
            .find("wgsl:")
            .and_then(|pos| text[pos + 5..].split(':').next()?.parse::<usize>().ok());
        let row = text
            .split_once('│')
            .and_then(|(n, _)| n.trim().parse::<usize>().ok());
        match header.or(row).and_then(|l| composed.origin(l)) {
            Some((file, ol)) => log.push_str(&format!("{text}   (= {file}:{ol})\n")),
            None => {
                log.push_str(text);
                log.push('\n');
            }
        }
    }
    log
}

/// Parses and validates composed WGSL with naga, reporting errors at the original file and line.
pub fn validate(composed: &Composed, kernel: &str) -> Result<naga::Module, ShaderError> {
    let module = naga::front::wgsl::parse_str(&composed.text).map_err(|e| ShaderError::Naga {
        kernel: kernel.to_string(),
        stage: "to parse",
        log: locate(
            composed,
            &e.emit_to_string(&composed.text),
            e.location(&composed.text).map(|l| l.line_number),
        ),
    })?;
    let mut validator = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    );
    validator.validate(&module).map_err(|e| ShaderError::Naga {
        kernel: kernel.to_string(),
        stage: "naga validation",
        log: locate(
            composed,
            &e.emit_to_string(&composed.text),
            e.location(&composed.text).map(|l| l.line_number),
        ),
    })?;
    Ok(module)
}

/// Composes and validates the kernel for `config`: the WGSL text a pipeline is created from.
pub fn kernel_source(config: &KernelConfig) -> Result<Composed, ShaderError> {
    kernel_source_paged(config, false)
}

/// [`kernel_source`] for a world in one sample page (`multi_page` false) or in several.
pub fn kernel_source_paged(
    config: &KernelConfig,
    multi_page: bool,
) -> Result<Composed, ShaderError> {
    let world = WorldVariant {
        multi_page,
        ..WorldVariant::default()
    };
    kernel_source_variant(config, world, false)
}

/// [`kernel_source`] for the uploaded world's variant (`MULTI_PAGE`, `SPARSE`), for display frames
/// (`display`: colour and distance per pixel instead of `PixelOut`, the `DISPLAY` define) or for
/// tests and tools.
pub fn kernel_source_variant(
    config: &KernelConfig,
    world: WorldVariant,
    display: bool,
) -> Result<Composed, ShaderError> {
    let mut defines = config.defines();
    for d in world.defines() {
        defines.push((d.into(), "1".into()));
    }
    if display {
        defines.push(("DISPLAY".into(), "1".into()));
    }
    let composed =
        preprocess(&KERNEL_FILES, &defines).map_err(|source| ShaderError::Preprocess {
            kernel: config.label(),
            source,
        })?;
    validate(&composed, &config.label())?;
    Ok(composed)
}

/// The query module of `config` for the uploaded world's variant (`MULTI_PAGE`, `SPARSE`) and a
/// batch of `kinds` (`QUERY_SPHERES_ONLY` for sphere casts alone): the
/// render kernel's files (its bindings and functions; its `render` entry point is not used), then
/// `query.wgsl`, composed and validated.
pub fn query_source_paged(
    config: &KernelConfig,
    world: WorldVariant,
    kinds: QueryKinds,
) -> Result<Composed, ShaderError> {
    let mut defines = config.defines();
    for d in world.defines().into_iter().chain(kinds.define()) {
        defines.push((d.into(), "1".into()));
    }
    let mut files: Vec<(&str, &str)> = KERNEL_FILES.to_vec();
    files.push(("query.wgsl", QUERY_WGSL));
    let label = format!("query-{}{}", config.label(), kinds.label());
    let composed = preprocess(&files, &defines).map_err(|source| ShaderError::Preprocess {
        kernel: label.clone(),
        source,
    })?;
    validate(&composed, &label)?;
    Ok(composed)
}
