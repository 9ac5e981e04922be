//! The kernel registry: every kernel stem, listed once.
//!
//! A stem names three files: `shaders/wgsl/{stem}.wgsl`, `shaders/cl/{stem}.cl` and the CPU twin
//! `crates/terrain-core/src/reference/{stem}.rs`. The render stages are listed in the order both
//! backends concatenate them; [`for_render_stages!`] hands them to a backend's own macro, so the
//! WGSL file list (`render_wgpu::shaders::KERNEL_FILES`) and the OpenCL source list
//! (`render_ocl::source::SOURCES`) are expanded from this list and a stage missing in either
//! language fails to compile (`include_str!`). The compute kernels (generation, occupancy, brush,
//! edit, fetch) are composed per module by the backends; their stems are in [`COMPUTE_STAGES`]; the
//! batched-query kernel, composed after the render stages, is [`QUERY_STAGES`]. A test checks every
//! stem of the lists against the three folders and the folders against the lists (a kernel file
//! outside the registry fails too).

/// Calls `$m!(sample, intersect, ...)` with the render stages in concatenation order (each file uses
/// only what the files before it define).
#[macro_export]
macro_rules! for_render_stages {
    ($m:ident) => {
        $m!(sample, intersect, traverse, raygen, shade, render)
    };
}

macro_rules! stems {
    ($($s:ident),*) => { [$(stringify!($s)),*] };
}

/// The render kernel's stages, in concatenation order.
pub const RENDER_STAGES: [&str; 6] = for_render_stages!(stems);

/// The compute kernels beside the renderer (each a module of its own in both backends).
pub const COMPUTE_STAGES: [&str; 6] = ["generate", "occupancy", "brush", "edit", "fetch", "pack"];

/// The batched-query kernel (rays and sphere casts for physics): composed after the render stages,
/// whose traversal, sampling and normal functions it calls, and built as a module (WGSL) or program
/// (OpenCL) of its own, so the render kernel does not carry it.
pub const QUERY_STAGES: [&str; 1] = ["query"];

/// Generated or shared headers in the kernel folders that are not stages of their own.
pub const WGSL_HEADERS: [&str; 3] = ["shared.wgsl", "pages.wgsl", "decode.wgsl"];
pub const CL_HEADERS: [&str; 3] = ["shared.h", "config.h", "vec3.h"];

/// Every kernel stem: the render stages, the compute kernels, the query kernel.
pub fn all_stems() -> Vec<&'static str> {
    RENDER_STAGES
        .iter()
        .chain(&COMPUTE_STAGES)
        .chain(&QUERY_STAGES)
        .copied()
        .collect()
}

/// The sample-page numbers `pageN` a kernel text names, sorted and deduplicated (whole identifiers
/// only: `sample_page`, `page_word` are not pages). The backends' tests hold the generated page
/// plumbing and the hand-written kernel files to `MAX_SAMPLE_PAGES` with it.
pub fn page_numbers(text: &str) -> Vec<usize> {
    let b = text.as_bytes();
    let mut v: Vec<usize> = text
        .match_indices("page")
        .filter(|(i, _)| *i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        .filter_map(|(i, _)| {
            let digits: String = text[i + 4..]
                .chars()
                .take_while(|c| c.is_ascii_digit())
                .collect();
            digits.parse().ok()
        })
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    /// The names in `dir` ending in `ext`, sorted, without `ext`.
    fn stems_in(dir: &str, ext: &str, skip: &[&str]) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(root().join(dir))
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| !skip.contains(&n.as_str()))
            .filter_map(|n| n.strip_suffix(ext).map(str::to_string))
            .collect();
        v.sort();
        v
    }

    #[test]
    fn every_stem_has_its_wgsl_cl_and_reference_twins() {
        let mut want: Vec<String> = all_stems().iter().map(|s| s.to_string()).collect();
        want.sort();
        let wgsl = stems_in("shaders/wgsl", ".wgsl", &WGSL_HEADERS);
        let cl = stems_in("shaders/cl", ".cl", &[]);
        // The reference's own helpers (the module root, the oracle of the accuracy tests).
        let reference = stems_in(
            "crates/terrain-core/src/reference",
            ".rs",
            &["mod.rs", "oracle.rs"],
        );
        assert_eq!(wgsl, want, "shaders/wgsl/*.wgsl vs the registry");
        assert_eq!(cl, want, "shaders/cl/*.cl vs the registry");
        assert_eq!(reference, want, "reference/*.rs vs the registry");
        // Every header the registry names exists, and the CL folder holds nothing else.
        for h in WGSL_HEADERS {
            assert!(root().join("shaders/wgsl").join(h).is_file(), "{h}");
        }
        let mut headers = stems_in("shaders/cl", ".h", &[]);
        headers.iter_mut().for_each(|h| h.push_str(".h"));
        let mut known: Vec<String> = CL_HEADERS.iter().map(|h| h.to_string()).collect();
        known.sort();
        assert_eq!(headers, known, "shaders/cl/*.h vs the registry");
    }

    /// The comparison above can fail: a stem without files is reported.
    #[test]
    fn a_missing_twin_is_reported() {
        let wgsl = stems_in("shaders/wgsl", ".wgsl", &WGSL_HEADERS);
        let mut want: Vec<String> = all_stems().iter().map(|s| s.to_string()).collect();
        want.push("nonexistent".into());
        want.sort();
        assert_ne!(wgsl, want);
    }
}
