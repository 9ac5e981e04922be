//! The OpenCL C sources: embedded with `include_str!`, concatenated in one fixed order, specialised
//! through `-D` build options from [`KernelConfig::defines`], and checked for unknown defines.
//!
//! Design: no `#include` (the device compiler's include path is not ours to control, and PoCL and
//! NVIDIA resolve it differently); each file is preceded by a `#line 1 "shaders/cl/<file>"`
//! directive, so build logs name the original file and line. `shared.h` is generated from
//! `terrain_core::layout::cl_header()` and committed; [`write_generated_header`] rewrites it.

use std::path::{Path, PathBuf};

use terrain_core::config::KernelConfig;
use terrain_core::layout::{cl_header, shared_constants};

/// One embedded kernel source file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SourceFile {
    /// Path relative to the repository root (what build logs and define errors report).
    pub path: &'static str,
    pub text: &'static str,
}

macro_rules! cl_file {
    ($name:expr) => {
        SourceFile {
            path: concat!("shaders/cl/", $name),
            text: include_str!(concat!("../../../shaders/cl/", $name)),
        }
    };
}

/// The headers and generate.cl's hashes (the bump map uses them), then every render stage of
/// `terrain_core::kernels` (its `for_render_stages!` list, in its order).
macro_rules! cl_stages {
    ($($stem:ident),*) => {
        [
            cl_file!("shared.h"),
            cl_file!("config.h"),
            cl_file!("vec3.h"),
            cl_file!("generate.cl"),
            $(cl_file!(concat!(stringify!($stem), ".cl"))),*
        ]
    };
}

/// Every kernel source in concatenation order: the generated header, specialisation macros and
/// vector helpers first, then the pipeline stages in dependency order (each file uses only what the
/// files before it define): the render stages of the kernel registry
/// (`terrain_core::kernels::RENDER_STAGES`).
pub const SOURCES: [SourceFile; 4 + terrain_core::kernels::RENDER_STAGES.len()] =
    terrain_core::for_render_stages!(cl_stages);

/// The query kernel's own file (`shaders/cl/query.cl`), built after [`SOURCES`] ([`query_source`]).
pub const QUERY_SOURCE: SourceFile = cl_file!("query.cl");

/// Name of the query kernel in [`query_source`].
pub const QUERY_KERNEL: &str = "query";

/// The program source of the batched-query kernel: the render program's files (their traversal,
/// sampling and normal functions; the `render` kernel comes along unused), then `query.cl`.
pub fn query_source() -> String {
    let mut files = SOURCES.to_vec();
    files.push(QUERY_SOURCE);
    concat_sources(&files)
}

/// Name of the render kernel in [`SOURCES`].
pub const RENDER_KERNEL: &str = "render";

/// Repository-relative path of the generated header.
pub const GENERATED_HEADER: &str = "shaders/cl/shared.h";

/// Concatenates `files` with `#line` directives so compiler messages point at the original files.
pub fn concat_sources(files: &[SourceFile]) -> String {
    let mut s = String::new();
    for f in files {
        s += &format!("#line 1 \"{}\"\n", f.path);
        s += f.text;
        if !f.text.ends_with('\n') {
            s.push('\n');
        }
    }
    s
}

/// Maps physical lines of a concatenated source back to `(file, line)` through its
/// `#line N "file"` directives: NVIDIA's compiler ignores them and reports `<kernel>:LINE:COL`.
pub fn original_location(source: &str, physical_line: usize) -> Option<(String, usize)> {
    let mut current: Option<(String, usize)> = None; // (file, original line of the next line)
    for (i, line) in source.lines().enumerate() {
        if i + 1 == physical_line {
            return current.filter(|_| !line.trim_start().starts_with("#line"));
        }
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix("#line") {
            let mut parts = rest.split_whitespace();
            let n = parts.next().and_then(|n| n.parse::<usize>().ok());
            let file = parts.next().map(|f| f.trim_matches('"').to_string());
            if let (Some(n), Some(file)) = (n, file) {
                current = Some((file, n));
                continue;
            }
        }
        if let Some((_, n)) = current.as_mut() {
            *n += 1;
        }
    }
    None
}

/// Rewrites `<kernel>:LINE:` / `<source>:LINE:` locations of a build log to `file:line:` of the
/// original files, keeping the physical location at the end of the line; other text is verbatim.
pub fn map_build_log(source: &str, log: &str) -> String {
    let mut out = String::with_capacity(log.len());
    for line in log.split_inclusive('\n') {
        let (body, nl) = line.strip_suffix('\n').map_or((line, ""), |b| (b, "\n"));
        let mapped = ["<kernel>:", "<source>:"].iter().find_map(|tag| {
            let pos = body.find(tag)?;
            let after = &body[pos + tag.len()..];
            let digits = after.len() - after.trim_start_matches(|c: char| c.is_ascii_digit()).len();
            let n: usize = after[..digits].parse().ok()?;
            let (file, orig) = original_location(source, n)?;
            Some(format!(
                "{}{file}:{orig}{} [{tag}{n}]",
                &body[..pos],
                &after[digits..]
            ))
        });
        out += mapped.as_deref().unwrap_or(body);
        out += nl;
    }
    out
}

/// The complete program source of the render kernel (the same text for every variant; variants
/// differ only in their `-D` options).
pub fn render_source() -> String {
    concat_sources(&SOURCES)
}

/// `-D NAME=VALUE` options of a variant, from `KernelConfig::defines()`.
pub fn define_options(config: &KernelConfig) -> String {
    config
        .defines()
        .iter()
        .map(|(k, v)| format!("-D {k}={v}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes `shaders/cl/shared.h` under the repository root `root` (the app's `gen-headers`).
/// Returns the path written.
pub fn write_generated_header(root: &Path) -> std::io::Result<PathBuf> {
    let path = root.join(GENERATED_HEADER);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&path, cl_header())?;
    Ok(path)
}

/// A preprocessor directive in a kernel source that the specialisation contract forbids.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DefineViolation {
    pub path: &'static str,
    /// 1-based line number.
    pub line: usize,
    pub message: String,
}

impl std::fmt::Display for DefineViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}: {}", self.path, self.line, self.message)
    }
}

fn identifiers(expr: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let b = expr.as_bytes();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c.is_ascii_alphabetic() || c == b'_' {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
            out.push(&expr[start..i]);
        } else if c.is_ascii_digit() {
            // Skip numeric literals and their suffixes (`0u`, `0x1Fu`).
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'.') {
                i += 1;
            }
        } else {
            i += 1;
        }
    }
    out
}

/// Checks that every name the sources test with `#ifdef`, `#ifndef`, `#if`/`#elif` (including
/// `defined(NAME)`) is a [`KernelConfig::known_defines`] name, a shared constant of `shared.h`, or a
/// macro the sources `#define` themselves (header guards, config.h's helpers), and that no file
/// uses `#include`. Returns every violation with its file and line.
pub fn check_defines(files: &[SourceFile]) -> Result<(), Vec<DefineViolation>> {
    let known = KernelConfig::known_defines();
    let consts: Vec<&str> = shared_constants().into_iter().map(|(n, _)| n).collect();
    // Names defined by the sources, anywhere (a guard is tested before its #define).
    let mut local: Vec<String> = Vec::new();
    for f in files {
        for line in f.text.lines() {
            let t = line.trim_start();
            if let Some(rest) = t.strip_prefix('#') {
                if let Some(def) = rest.trim_start().strip_prefix("define") {
                    if let Some(name) = identifiers(def).first() {
                        local.push((*name).to_string());
                    }
                }
            }
        }
    }
    let allowed = |name: &str| {
        known.contains(&name) || consts.contains(&name) || local.iter().any(|l| l == name)
    };
    let mut errs = Vec::new();
    for f in files {
        for (ln, line) in f.text.lines().enumerate() {
            let t = line.trim_start();
            let Some(rest) = t.strip_prefix('#') else {
                continue;
            };
            let rest = rest.trim_start();
            let (directive, expr) = rest.split_at(
                rest.find(|c: char| !c.is_ascii_alphanumeric())
                    .unwrap_or(rest.len()),
            );
            // Drop a trailing `//` comment from the expression.
            let expr = expr.split("//").next().unwrap_or("");
            let names: Vec<&str> = match directive {
                "ifdef" | "ifndef" => identifiers(expr).into_iter().take(1).collect(),
                "if" | "elif" => identifiers(expr)
                    .into_iter()
                    .filter(|n| *n != "defined")
                    .collect(),
                "include" => {
                    errs.push(DefineViolation {
                        path: f.path,
                        line: ln + 1,
                        message:
                            "`#include` is not allowed: sources are concatenated in a fixed order \
                                  (render_ocl::source::SOURCES)"
                                .into(),
                    });
                    continue;
                }
                _ => continue,
            };
            for n in names {
                if !allowed(n) {
                    errs.push(DefineViolation {
                        path: f.path,
                        line: ln + 1,
                        message: format!(
                            "`#{directive}` tests `{n}`, which is not one of KernelConfig::known_defines() \
                             {known:?}, a shared constant, or a macro the sources define"
                        ),
                    });
                }
            }
        }
    }
    if errs.is_empty() {
        Ok(())
    } else {
        Err(errs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_sources_use_only_known_defines() {
        if let Err(e) = check_defines(&SOURCES) {
            let lines: Vec<String> = e.iter().map(|v| v.to_string()).collect();
            panic!("{}", lines.join("\n"));
        }
    }

    #[test]
    fn unknown_define_is_reported_with_file_and_line() {
        let bad = SourceFile {
            path: "shaders/cl/bad.cl",
            text: "// bad\n#ifdef FEAT_WATER\n#endif\n#ifdef FEAT_WATTER\n#endif\n#if defined(GENERIC) || defined(NOPE)\n#endif\n#include \"x.h\"\n",
        };
        let e = check_defines(&[bad]).unwrap_err();
        let s: Vec<String> = e.iter().map(|v| v.to_string()).collect();
        assert_eq!(e.len(), 3, "{s:?}");
        assert!(
            s[0].starts_with("shaders/cl/bad.cl:4: ") && s[0].contains("FEAT_WATTER"),
            "{s:?}"
        );
        assert!(
            s[1].starts_with("shaders/cl/bad.cl:6: ") && s[1].contains("NOPE"),
            "{s:?}"
        );
        assert!(
            s[2].starts_with("shaders/cl/bad.cl:8: ") && s[2].contains("#include"),
            "{s:?}"
        );
    }

    #[test]
    fn every_file_starts_with_a_purpose_comment() {
        for f in SOURCES {
            let first = f.text.lines().next().unwrap_or("");
            assert!(
                first.starts_with("// ") && first.len() > 10,
                "{}: {first:?}",
                f.path
            );
        }
    }

    #[test]
    fn every_cl_file_disables_contraction() {
        for f in SOURCES
            .iter()
            .filter(|f| f.path.ends_with(".cl") || f.path.ends_with("vec3.h"))
        {
            assert!(
                f.text.contains("#pragma OPENCL FP_CONTRACT OFF"),
                "{}",
                f.path
            );
        }
    }

    #[test]
    fn no_forbidden_builtins() {
        // Builtins whose precision or evaluation order is the implementation's, and fast-math knobs.
        let forbidden = [
            "normalize(",
            "length(",
            "pow(",
            "powr(",
            "pown(",
            "rsqrt(",
            "native_",
            "half_",
            "mad(",
            "fma(",
            " dot(",
        ];
        for f in SOURCES {
            for (ln, line) in f.text.lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                for w in forbidden {
                    assert!(!code.contains(w), "{}:{}: uses `{w}`", f.path, ln + 1);
                }
            }
        }
    }

    #[test]
    fn nvidia_style_locations_map_to_original_files() {
        let files = [
            SourceFile {
                path: "shaders/cl/a.h",
                text: "// a\n#define A 1\n",
            },
            SourceFile {
                path: "shaders/cl/b.cl",
                text: "// b\nvoid f() {}\nint g() { return x; }\n",
            },
        ];
        let src = concat_sources(&files);
        // Physical lines: 1 #line, 2-3 a.h, 4 #line, 5-7 b.cl.
        assert_eq!(
            original_location(&src, 3),
            Some(("shaders/cl/a.h".into(), 2))
        );
        assert_eq!(
            original_location(&src, 7),
            Some(("shaders/cl/b.cl".into(), 3))
        );
        let log =
            "<kernel>:7:20: error: use of undeclared identifier 'x'\n    int g() { return x; }\n";
        let m = map_build_log(&src, log);
        assert!(
            m.starts_with(
                "shaders/cl/b.cl:3:20: error: use of undeclared identifier 'x' [<kernel>:7]\n"
            ),
            "{m}"
        );
        assert!(m.ends_with("    int g() { return x; }\n"), "{m}");
        // Locations that already name a file (PoCL honours #line) stay as they are.
        let pocl = "shaders/cl/b.cl:3:20: error: x\n";
        assert_eq!(map_build_log(&src, pocl), pocl);
    }

    /// The page arguments are generated from `MAX_SAMPLE_PAGES` (OpenCL C has no buffer arrays as
    /// kernel arguments): `shared.h`'s macros name exactly `page0..page{MAX_SAMPLE_PAGES - 1}`, each
    /// once per macro, and no other file spells a page by number (but page 0, read directly by a
    /// one-page world).
    #[test]
    fn pages_are_generated_from_max_sample_pages() {
        use terrain_core::kernels::page_numbers;
        use terrain_core::packed::MAX_SAMPLE_PAGES;
        let header = terrain_core::layout::cl_pages();
        let all: Vec<usize> = (0..MAX_SAMPLE_PAGES).collect();
        assert_eq!(page_numbers(&header), all, "shared.h's page macros");
        for k in 0..MAX_SAMPLE_PAGES {
            for needle in [
                format!("    __global const uint* page{k};"),
                format!("(v).page{k} = page{k};"),
                format!("return (v)->page{k};"),
            ] {
                assert_eq!(header.matches(&needle).count(), 1, "{needle}");
            }
        }
        let committed = SOURCES
            .iter()
            .find(|f| f.path == GENERATED_HEADER)
            .unwrap()
            .text;
        assert!(
            committed.contains(&header),
            "shared.h holds the generated page macros"
        );
        for f in SOURCES.iter().chain(&crate::compute::COMPUTE_SOURCES) {
            // Page 0 by name only where a one-page world reads it without the switch.
            if f.path != GENERATED_HEADER {
                let spelled = page_numbers(f.text);
                assert!(
                    spelled.iter().all(|&k| k == 0),
                    "{} spells {spelled:?}",
                    f.path
                );
            }
        }
        // The check can fail: a page spelled by hand is caught.
        assert_eq!(page_numbers("view.page3 = page3;"), vec![3]);
    }

    /// Both programs' files are registry stems or registry headers, and the render program holds
    /// every render stage in the registry's order.
    #[test]
    fn sources_follow_the_kernel_registry() {
        use terrain_core::kernels::{all_stems, CL_HEADERS, RENDER_STAGES};
        let name = |f: &SourceFile| f.path.strip_prefix("shaders/cl/").unwrap().to_string();
        for f in SOURCES.iter().chain(&crate::compute::COMPUTE_SOURCES) {
            let n = name(f);
            match n.strip_suffix(".cl") {
                Some(stem) => assert!(all_stems().contains(&stem), "{n} is not a registry stem"),
                None => assert!(
                    CL_HEADERS.contains(&n.as_str()),
                    "{n} is not a registry header"
                ),
            }
        }
        let stages: Vec<String> = SOURCES[4..].iter().map(name).collect();
        let want: Vec<String> = RENDER_STAGES.iter().map(|s| format!("{s}.cl")).collect();
        assert_eq!(stages, want);
    }

    #[test]
    fn define_options_follow_kernel_config() {
        let cfg = KernelConfig::Generic {
            precision: terrain_core::Precision::U8,
        };
        let o = define_options(&cfg);
        assert!(o.starts_with("-D PRECISION=3 -D GENERIC=1"), "{o}");
        assert!(o.contains("-D FEAT_WATER=1"), "{o}");
    }
}
